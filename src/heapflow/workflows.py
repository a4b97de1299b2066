"""The library's end-to-end workflows: what each ``heapflow`` command does, callable from
Python (the commands only parse their options, call one of these and print).

    from heapflow.workflows import run_demo, measure_runs, fit_fields, make_figures_from

    fit = run_demo(None, "runs/demo")                  # DEM, fields, fits, model, figures
    ds = measure_runs(["runs/a"], "a.nc", window=0.05)  # heapflow analyze
    fit = fit_fields("a.nc", model="auto")              # heapflow fit

Every quantity is SI (m, s, kg, m^2/s for the flux per unit gap q), angles in degrees.
Errors are one-line :class:`~heapflow.errors.HeapflowError` messages; some name the
command-line option that sets the value (``--seeds``, ``--window``, ...). The video
workflows are in :mod:`heapflow.video.pipeline`, the engine benchmark in
:mod:`heapflow.bench`.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

#: The packaged configs of ``heapflow demo`` (copies of examples/heap_medium.toml and,
#: for ``--quick``, examples/heap_small.toml).
DEFAULT_CONFIG = "demo_slow_to_fast.toml"
QUICK_CONFIG = "demo_quick.toml"

#: Units of the RMS differences measured - model (:func:`model_rms_line`).
_RMS_UNITS = {"q_dev": "m^2/s", "h_dev": "m", "mean_slope": "deg"}


def packaged_config(name: str = DEFAULT_CONFIG) -> Path:
    """Path of a config shipped inside the package (``heapflow/data``)."""
    return Path(str(resources.files("heapflow") / "data" / name))


def jsonable(obj):
    """NaN and inf become null, numpy scalars floats: strict JSON."""
    if isinstance(obj, dict):
        return {k: jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    if hasattr(obj, "item") and not isinstance(obj, str):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def model_rms_line(rms: dict, label: str = "") -> str:
    """"RMS measured - model[ (label)]: q_dev = .. m^2/s, h_dev = .. m, mean_slope = ..
    deg" from the ``model_rms`` record of a fit."""
    head = f"RMS measured - model ({label}): " if label else "RMS measured - model: "
    return head + ", ".join(f"{k} = {rms[k]:.3g} {u}" for k, u in _RMS_UNITS.items()
                            if k in rms)


def _compress(ds) -> None:
    for v in ds.data_vars:
        ds[v].encoding.update(zlib=True, complevel=4)


# --- heapflow demo -------------------------------------------------------------------


def _demo_runs(base, outdir: Path, seeds: int, threads, overwrite: bool, resume: bool,
               progress: bool, echo) -> list[Path]:
    from .heap import run_heap

    rundirs = []
    for k in range(seeds):
        cfg = base.model_copy(deep=True)
        cfg.run.seed = base.run.seed + k
        rd = outdir / f"run_seed{cfg.run.seed}"
        echo(f"[1/4] DEM run {k + 1}/{seeds}: seed {cfg.run.seed} -> {rd}")
        run_heap(cfg, rd, progress=progress, resume=resume and rd.exists(),
                 overwrite=overwrite, threads=threads)
        rundirs.append(rd)
    return rundirs


def _demo_fit(fields, outdir: Path, rundirs: list[Path], echo):
    """Fits, the moving-front model with the fitted constants, fit.json. Returns (fit,
    model Dataset or None)."""
    from .analysis.fits import compare_with_model, fit_all, predict_model
    from .io.atomic import atomic_write_text
    from .io.netcdf import write_fields
    from .provenance import with_provenance

    fit = fit_all(fields)
    model = None
    try:
        model = predict_model(fields, fit)
    except Exception as exc:  # the model refuses unphysical fitted constants; say so
        fit["model_error"] = str(exc).splitlines()[0]
        echo(f"      model not run: {fit['model_error']}")
    if model is not None:
        write_fields(model, outdir / "model.nc")
        fit["model_rms"] = compare_with_model(fields, model)
        fit["model_rms"]["model"] = "moving-front (heapflow.model.solve)"
    fit["runs"] = [str(r) for r in rundirs]
    atomic_write_text(outdir / "fit.json",
                      json.dumps(jsonable(with_provenance(fit)), indent=2) + "\n")
    return fit, model


def run_demo(config=None, outdir="runs/demo", seeds: int = 1, threads: int | None = None,
             overwrite: bool = False, resume: bool = False, progress: bool = True,
             echo: Callable[[str], Any] = print, quick: bool = False) -> dict:
    """The main job, end to end: a reduced-scale feed-rate transition in the DEM (one run
    per seed: seed, seed + 1, ...), the measured fields (ensemble-averaged), the fits (A,
    B, C, front exponent, mean slopes), the moving-front model with the fitted constants,
    the paper's figures and a table of the fitted values beside the paper's.

    ``config``: a heap run config (TOML path; default: the packaged slow-to-fast demo,
    W = 0.3 m; ``quick``: the packaged 10 cm heap instead). ``threads``: DEM threads
    (default: run.threads). ``overwrite`` starts over in ``outdir``, ``resume`` continues
    interrupted runs. Writes ``outdir/{run_seedN/, fields.nc, model.nc, fit.json,
    figures/}``; ``echo`` receives the progress lines. Returns the fit dictionary (also
    in ``outdir/fit.json``)."""
    from .analysis.fits import print_table
    from .analysis.pipeline import analyze_runs
    from .config import read_toml
    from .errors import ConfigError
    from .heap.config import heap_config_from_dict
    from .io.netcdf import write_fields
    from .report.figures import make_figures

    if quick:
        if config is not None:
            raise ConfigError("--quick: give either a CONFIG or --quick, not both")
        config = packaged_config(QUICK_CONFIG)
    config = packaged_config() if config is None else Path(config)
    if seeds < 1:
        raise ConfigError("--seeds: must be >= 1")
    base = heap_config_from_dict(read_toml(config), source=str(config))  # validate first
    outdir = Path(outdir)
    if outdir.exists() and any(outdir.iterdir()) and not (overwrite or resume):
        raise ConfigError(f"{outdir}: exists and is not empty (use --resume or --overwrite)")
    outdir.mkdir(parents=True, exist_ok=True)

    rundirs = _demo_runs(base, outdir, seeds, threads, overwrite, resume, progress, echo)
    echo("[2/4] measuring fields (surface, flux, slopes, h~, q~, front, mean slope)")
    fields = analyze_runs(rundirs)
    write_fields(fields, outdir / "fields.nc")
    echo("[3/4] fitting A, B, C, front exponent, mean slopes; moving-front model")
    fit, model = _demo_fit(fields, outdir, rundirs, echo)
    echo("[4/4] figures")
    paths = make_figures(fields, outdir / "figures", fit=fit, model=model)
    print_table(fit, title=f"heapflow demo: {config.name}, {seeds} seed(s)")
    if "model_rms" in fit:
        echo(model_rms_line(fit["model_rms"]))
    for p in paths:
        echo(f"wrote {p}")
    echo(f"wrote {outdir / 'fields.nc'}, {outdir / 'fit.json'}")
    return fit


# --- heapflow simulate, steady, export -----------------------------------------------


def simulate(config, output, *, engine: str = "heapflow", np: int = 1,
             threads: int | None = None, resume: bool = False, overwrite: bool = False,
             progress: bool = True, launcher: str | None = None) -> Path:
    """The bounded-heap DEM run of ``config`` (TOML) into the run directory ``output``
    with our engine (``engine="heapflow"``, ``threads`` CPU threads) or LAMMPS
    (``engine="lammps"``, ``np`` MPI ranks started by ``launcher``, e.g.
    ``"srun -n {np}"``; default mpirun): preparation at q1, the feed change at
    t = 0, the relaxation. ``resume`` continues from the checkpoint, ``overwrite``
    replaces an existing run. Returns the run directory."""
    from .errors import ConfigError

    if resume and overwrite:
        raise ConfigError("--resume and --overwrite exclude each other")
    if engine == "lammps":
        from .backends.lammps import run_lammps

        return run_lammps(config, output, np=np, resume=resume, overwrite=overwrite,
                          progress=progress, launcher=launcher)
    if engine != "heapflow":
        raise ConfigError(f"--engine: {engine!r} is not 'heapflow' or 'lammps'")
    if launcher is not None:
        raise ConfigError("--launcher: only with --engine lammps")
    from .heap import run_heap

    return run_heap(config, output, progress=progress, resume=resume, overwrite=overwrite,
                    threads=threads)


def steady_check(rundir: Path, window: float | None = None,
                 tolerance: float | None = None) -> dict:
    """:func:`heapflow.heap.steady.steady_state_from_store` on the sampled surface of
    ``RUNDIR/run.h5`` over the last ``window`` seconds (s) before t = 0 (default: the run's
    ``preparation.steady_window``), with ``tolerance`` (default: the run's
    ``preparation.steady_tolerance``). Returns the record plus ``window``, ``tolerance``
    and ``message``."""
    from .errors import ConfigError
    from .heap.steady import steady_state_from_store
    from .io.runstore import open_run, read_run_config, run_file_path

    cfg = read_run_config(rundir)
    prep = cfg.get("preparation", {})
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
    bin_width = cfg.get("sampling", {}).get("surface_bin")
    rec, _, msg = steady_state_from_store(run_file_path(rundir), q1, width, fzw, window,
                                          tolerance, bin_width=bin_width)
    if rec is None:
        raise ConfigError(f"--window: {msg}")
    return dict(rec, window=window, tolerance=tolerance, message=msg)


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

    from .errors import ConfigError
    from .io.runstore import open_run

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
            from .io.dump import export_dump

            return export_dump(out / "run.dump", snaps, box)
        if fmt == "gsd":
            from .io.hoomd_gsd import export_gsd

            return export_gsd(out / "run.gsd", snaps, box)
        from .io.vtk import export_vtk

        return export_vtk(out, snaps)


# --- heapflow analyze, fit, figures --------------------------------------------------


def measure_runs(rundirs: Sequence, output=None, **options):
    """Measured fields of one or more run directories (several: the ensemble average over
    repeated runs): surface height, velocity, packing fraction, flux, slopes, h~, q~,
    front, mean slope (:func:`heapflow.analysis.pipeline.analyze_runs`, which documents
    the ``options``: source, window (s), dumps, dt (s), t_change (s), q1, q2 (m^2/s),
    width, gap, diameter, feed_zone_width (m), phi_bar, rates, surface, progress).
    Written compressed to the netCDF file ``output`` when given; returns the Dataset."""
    from .analysis.pipeline import analyze_runs
    from .errors import HeapflowError
    from .io.netcdf import write_fields

    if options.get("dumps") and len(rundirs) > 1:
        raise HeapflowError("--dump: give one run directory with explicit dump files")
    ds = analyze_runs(list(rundirs), **options)
    _compress(ds)
    if output is not None:
        write_fields(ds, output)
    return ds


def _model_against(ds, fit: dict, model) -> Any:
    """The model Dataset to compare with: None, the moving-front model with the fitted
    constants (``model="auto"``), or the netCDF file ``model``."""
    from .io.netcdf import read_fields

    if model is None:
        return None
    if model == "auto":
        from .analysis.fits import predict_model

        return predict_model(ds, fit)
    return read_fields(Path(model))


def fit_fields(fields, output=None, *, method: str = "deming", confidence: float = 0.95,
               deming_ratio: float | None = None, include_feed_zone: bool = False,
               ci: str = "formal", model=None) -> dict:
    """Fit q = -A dh/dx + B (``method``: deming | ols_q_on_slope | ols_slope_on_q; all are
    computed; ``deming_ratio``: var(q)/var(dh/dx) in (m^2/s)^2, default from the
    frame-to-frame noise), x_f = sqrt(C t), the front exponent and the mean slopes of the
    fields file ``fields``, with ``confidence`` intervals (``ci``: formal | bootstrap).
    ``model``: a model fields file, or "auto" (the moving-front model with the fitted A,
    B and the measured angles), to compare with: RMS of q~, h~, mean slope in
    ``fit["model_rms"]``. Writes JSON to ``output`` when given; returns the fit."""
    from .analysis.fits import compare_with_model, fit_all
    from .io.atomic import atomic_write_text
    from .io.netcdf import read_fields
    from .provenance import with_provenance

    ds = read_fields(fields, required=("surface_height", "h_dev", "x_front", "mean_slope"))
    fit = fit_all(ds, confidence=confidence, method=method, deming_ratio=deming_ratio,
                  include_feed_zone=include_feed_zone, ci=ci)
    mds = _model_against(ds, fit, model)
    if mds is not None:
        fit["model_rms"] = compare_with_model(ds, mds)
        fit["model_rms"]["model"] = ("moving-front (heapflow.model.solve)" if model == "auto"
                                     else str(model))
    if output is not None:
        atomic_write_text(output, json.dumps(jsonable(with_provenance(fit)), indent=2) + "\n")
    return fit


def make_figures_from(fields, outdir="figures", *, model=None,
                      method: str = "deming") -> list[Path]:
    """The paper's figures of the fields file ``fields`` in ``outdir``, PNG and PDF:
    Fig. 1/2-style (wedge) and Fig. 3-style (transition) panels (surface-only fields,
    e.g. from video: the wedge panels only), with the ``method`` flux-slope fit. ``model``:
    model fields (netCDF) to draw against the measurement, or "auto" (the moving-front
    model with the fitted A and the measured angles). Returns the written paths."""
    from .analysis.fits import fit_all
    from .io.netcdf import read_fields
    from .report.figures import make_figures

    ds = read_fields(fields, required=("h_dev", "surface_height", "x_front", "mean_slope"))
    fit = fit_all(ds, method=method)
    return make_figures(ds, outdir, fit=fit, model=_model_against(ds, fit, model))


# --- heapflow model ------------------------------------------------------------------

#: Sections of a DEM run config that the continuum model does not read.
_HEAP_SECTIONS = {"particles", "contact", "run", "preparation", "sampling", "static_bed",
                  "feeder"}


@dataclass
class ModelRun:
    """A continuum model run: the ``dataset`` and its ``summary`` {C (m^2/s), t_wall (s),
    final_mean_slope (deg)}, None where not defined."""

    dataset: Any
    summary: dict


def _merge_overrides(data: dict, flags: dict) -> dict:
    """Put override values (numbers or strings with units) into the config dict."""
    geometry = dict(data.get("geometry", {}))
    feed = dict(data.get("feed", {}))
    model = dict(data.get("model", {}))
    if flags.get("width") is not None:
        geometry["width"] = flags["width"]
    if flags.get("q1") is not None or flags.get("q2") is not None:
        if feed.get("kind", "step") != "step":
            feed = {}
        feed["kind"] = "step"
        for k in ("q1", "q2"):
            if flags.get(k) is not None:
                feed[k] = flags[k]
    for key in ("alpha1", "alpha_w", "A", "B", "nx", "variant", "times"):
        if flags.get(key) is not None:
            model[key] = flags[key]
    if flags.get("fit_beyond_feed_zone"):
        model["slope_fit"] = "beyond-feed-zone"
    out = dict(data)
    if geometry:
        out["geometry"] = geometry
    if feed:
        out["feed"] = feed
    out["model"] = model
    return out


def model_summary(ds) -> dict:
    """{C (m^2/s), t_wall (s), final_mean_slope (deg)} of a model Dataset; None where not
    finite."""

    def num(v):
        v = float(v)
        return v if math.isfinite(v) else None

    return {
        "C": num(ds.attrs.get("C", float("nan"))),
        "t_wall": num(ds.attrs.get("t_wall", float("nan"))),
        "final_mean_slope": num(ds.mean_slope.values[-1]),
    }


def run_model(config=None, overrides: dict | None = None, output=None,
              plot=None) -> ModelRun:
    """Run a continuum model of a feed-rate transition (moving-front, Fickian or
    nonlinear) from ``config`` (TOML with [geometry], [feed], [model]; a DEM run config
    serves too) and/or ``overrides``: q1, q2 (m^2/s), width (m), alpha1, alpha_w (deg),
    A, B (m^2/s), times (s, a list), nx, variant, fit_beyond_feed_zone, numbers or strings
    with units; overrides win. Everything is validated before anything is computed or
    written. Writes netCDF to ``output`` (.nc) and a Fig. 3-style PNG to ``plot`` (.png)
    when given. Returns a :class:`ModelRun`."""
    from .config import read_toml, validate
    from .errors import ConfigError
    from .model.config import ModelRunConfig, run_config

    config = Path(config) if config is not None else None
    data = read_toml(config) if config is not None else {}
    if config is not None and _HEAP_SECTIONS & set(data):
        # a DEM run config (heapflow simulate) serves the model too: validate it as one,
        # then keep the sections the model reads
        from .heap.config import HeapRunConfig

        validate(HeapRunConfig, data, source=str(config))
        data = {k: v for k, v in data.items() if k not in _HEAP_SECTIONS}
    data = _merge_overrides(data, overrides or {})
    if "feed" not in data:
        raise ConfigError("feed: give a config file with [feed] or --q1 and --q2")
    source = str(config) if config is not None else "command line"
    cfg = validate(ModelRunConfig, data, source=source)
    for path, suffix in ((output, ".nc"), (plot, ".png")):
        if path is not None and Path(path).suffix.lower() != suffix:
            raise ConfigError(f"{path}: expected a {suffix} file name")
    ds = run_config(cfg, base_dir=config.parent if config is not None else None)
    png = None
    if plot is not None:
        from .report.model_figures import figure_png_bytes

        png = figure_png_bytes(ds)
    if output is not None:
        from .io.netcdf import write_fields

        write_fields(ds, output)
    if png is not None:
        from .io.atomic import atomic_write_bytes

        atomic_write_bytes(plot, png)
    return ModelRun(ds, model_summary(ds))


# --- heapflow lammps-check -----------------------------------------------------------


def lammps_check() -> dict:
    """The LAMMPS installation (version, GRANULAR, MPI, the lmp and mpirun executables)
    and the contact mapping on one binary collision: two d = 2 mm spheres (classes
    1.8-2.2 mm) at 2500 kg/m^3, t_c = 1e-4 s, e = 0.8, dt = t_c/40; the measured
    ``collision`` {e, t_c (s)} should equal the configured ones."""
    from .backends.lammps_checks import collide
    from .backends.lammps_contact import contact_coefficients
    from .backends.lammps_env import check_lammps, find_executable
    from .dem.material import default_timestep

    info = check_lammps()
    t_c = 1e-4
    co = contact_coefficients(1.8e-3, 2.2e-3, 2500.0, t_c, 0.8)
    res = collide(co, 2e-3, 2e-3, 0.5, default_timestep(t_c), 2500.0)
    return dict(info, lmp=find_executable("lmp"), mpirun=find_executable("mpirun"),
                collision=res)
