"""``heapflow simulate``, ``steady`` and ``export``."""

from __future__ import annotations

from pathlib import Path

from ..errors import HeapflowError
from .common import _stderr, warn_implausible
from .plans import default_sections_note, say_estimate

# --- heapflow simulate, steady, export -----------------------------------------------


def simulate(config, output, *, engine: str = "heapflow", np: int = 1,
             threads: int | None = None, resume: bool = False, overwrite: bool = False,
             progress: bool = True, launcher: str | None = None) -> Path:
    """The bounded-heap DEM run of ``config`` (TOML) into the run directory ``output``
    with our engine (``engine="heapflow"``, ``threads`` CPU threads), our engine on a CUDA
    GPU (``engine="cuda"``; the CUDA simulator under NUMBA_ENABLE_CUDASIM=1) or LAMMPS
    (``engine="lammps"``, ``np`` MPI ranks started by ``launcher``, e.g.
    ``"srun -n {np}"``; default mpirun): preparation at q1, the feed change at
    t = 0, the relaxation. ``resume`` continues from the checkpoint, ``overwrite``
    replaces an existing run. Returns the run directory."""
    from ..errors import ConfigError

    if resume and overwrite:
        raise ConfigError("--resume and --overwrite exclude each other")
    if resume and not Path(output).is_dir():
        raise ConfigError(f"--resume: {output} does not exist (nothing to continue; leave "
                          "out --resume to start a new run there)")
    from ..engines.registry import engine_name

    kind = engine_name(engine)
    _warn_config_file(config)
    if kind == "lammps":
        from ..backends.lammps import run_lammps

        return run_lammps(config, output, np=np, resume=resume, overwrite=overwrite,
                          progress=progress, launcher=launcher)
    if launcher is not None:
        raise ConfigError("--launcher: only with --engine lammps")
    from ..heap import run_heap

    if not resume:
        from ..heap.config import load_heap_config
        from ..heap.run import check_memory

        cfg = load_heap_config(config)
        check_memory(cfg)  # before the calibration: a heap that cannot fit is not timed
        for line in default_sections_note(config):
            _stderr(line)
        say_estimate(cfg, 1, threads, _stderr)
    return run_heap(config, output, progress=progress, resume=resume, overwrite=overwrite,
                    threads=threads, engine=kind)


def _warn_config_file(config) -> None:
    """Plausible-range warnings of a heap config file (nothing if it does not load: the
    run reports that itself)."""
    from ..heap.config import load_heap_config

    try:
        cfg = load_heap_config(config)
    except HeapflowError:
        return
    warn_implausible(cfg, _stderr)


def steady_check(rundir: Path, window: float | None = None,
                 tolerance: float | None = None) -> dict:
    """:func:`heapflow.heap.steady.steady_state_from_store` on the sampled surface of
    ``RUNDIR/run.h5`` over the last ``window`` seconds (s) before t = 0 (default: the run's
    ``preparation.steady_window``), with ``tolerance`` (default: the run's
    ``preparation.steady_tolerance``). Returns the record plus ``window``, ``tolerance``
    and ``message``. When the check cannot run, the error says why: no fields sampled
    before t = 0, or fewer than three windows inside the check window (naming where the
    window came from and the longest one that would work)."""
    from ..errors import ConfigError, DataFileError
    from ..heap.steady import steady_state_from_store
    from ..io.runstore import open_run, read_run_config, run_file_path

    cfg = read_run_config(rundir)
    prep = cfg.get("preparation", {})
    given = window is not None
    window = float(prep.get("steady_window", 0.5)) if window is None else float(window)
    tolerance = (float(prep.get("steady_tolerance", 0.1)) if tolerance is None
                 else float(tolerance))
    if window <= 0:
        raise ConfigError(f"--window: must be positive, got {window} s")
    if not 0 < tolerance < 1:
        raise ConfigError(f"--tolerance: must lie between 0 and 1, got {tolerance}")
    with open_run(rundir) as run:
        q1 = float(run.attrs["q1"])
        width = float(run.attrs["width"])
        fzw = float(run.attrs["feed_zone_width"])
    _steady_record_span(run_file_path(rundir), window, given, cfg)
    bin_width = cfg.get("sampling", {}).get("surface_bin")
    rec, _, msg = steady_state_from_store(run_file_path(rundir), q1, width, fzw, window,
                                          tolerance, bin_width=bin_width)
    if rec is None:  # pragma: no cover - _steady_record_span raised already
        raise DataFileError(f"{rundir}: {msg}")
    return dict(rec, window=window, tolerance=tolerance, message=msg)


def _steady_record_span(path: Path, window: float, given: bool, cfg: dict) -> None:
    """Raise the real reason why the steady check cannot run on ``path`` over ``window``."""
    import h5py
    import numpy as np

    from ..errors import ConfigError, DataFileError

    with h5py.File(path, "r") as f:
        t = f["fields/t"][()] if "fields/t" in f else np.zeros(0)
    before = t[t <= 0]
    if before.size == 0:
        raise DataFileError(
            f"{path}: no fields were sampled before t = 0 (the run was stopped before its "
            "q1 stage was sampled, or sampling.sample_preparation is false), so there is "
            "nothing to check")
    inside = before[before >= -window]
    if inside.size >= 3:
        return
    span = float(-before.min()) if before.size else 0.0
    sw = cfg.get("sampling", {}).get("window", "?")
    source = (f"--window {window:g} s" if given else
              f"the run's preparation.steady_window = {window:g} s (no --window given)")
    hint = (f"--window {span:g} s takes in all of them" if before.size >= 3
            else "too few for any window")
    raise ConfigError(
        f"{path}: the check needs 3 sampled windows (sampling.window = {sw} s) within "
        f"{source}, but {inside.size} lie there: the q1 stage is recorded for "
        f"{span:g} s before t = 0 ({before.size} windows); {hint}")


def export_run(rundir: Path, fmt: str, out: Path | None = None,
               include_static: bool = True) -> Path:
    """Write every snapshot of ``RUNDIR/run.h5`` (with the ``/static`` record, so each frame
    is the whole heap; type 1 free, 2 frozen, 3 static) as one LAMMPS text dump
    (``RUNDIR/export/run.dump``, :func:`heapflow.io.dump.export_dump`: ``ff ff ff``
    bounds, ids >= 1), as VTK PolyData files with a ParaView collection
    (``RUNDIR/export/run.pvd``, :func:`heapflow.io.vtk.export_vtk`) or as GSD
    (``RUNDIR/export/run.gsd``, :func:`heapflow.io.hoomd_gsd.export_gsd`). Returns the
    written path."""
    import numpy as np

    from ..errors import ConfigError
    from ..io.runstore import open_run

    rundir = Path(rundir)
    out = Path(out) if out is not None else rundir / "export"
    if fmt not in ("lammps-dump", "vtk", "gsd"):
        raise ConfigError(f"--format: {fmt!r} is not 'lammps-dump', 'vtk' or 'gsd'")
    with open_run(rundir) as run:
        if not run.has_snapshots:
            raise ConfigError(f"{run.path}: holds no snapshots to export")
        box = np.array([[0.0, run.width], [0.0, run.gap],
                        [0.0, float(run.attrs.get("height", 1.0))]])
        snaps = run.iter_snapshots(include_static=include_static)
        out.mkdir(parents=True, exist_ok=True)
        if fmt == "lammps-dump":
            from ..io.dump import export_dump

            return export_dump(out / "run.dump", snaps, box)
        if fmt == "gsd":
            from ..io.hoomd_gsd import export_gsd

            return export_gsd(out / "run.gsd", snaps, box)
        from ..io.vtk import export_vtk

        return export_vtk(out, snaps)
