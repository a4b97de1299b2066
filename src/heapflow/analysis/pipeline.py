"""Run directory -> measured fields (the ``heapflow analyze`` pipeline).

:func:`analyze_run` reads one run directory (docs/contracts.md): the sampled ``/fields`` of
``run.h5`` when present, else its particle snapshots, else LAMMPS dump files in the
directory; :func:`analyze_runs` averages several runs (different seeds) into one ensemble
Dataset. The inputs a measurement needs (W, T, q1, q2, feed zone, d) come from
``run.h5``'s attributes and the resolved ``config.toml``; keyword overrides win.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..errors import ConfigError, DataFileError, HeapflowError
from ..io.runstore import open_run, read_run_config, run_file_path
from ..units import STANDARD_GRAVITY
from .base import DumpFrames, RunSnapshotFrames
from .fields import RunInfo, build_fields, ensemble_average
from .surface import local_slope  # noqa: F401  (re-exported for convenience)

DUMP_PATTERNS = ("*.dump", "*.dump.gz", "dump.*", "*.lammpstrj", "*.lammpstrj.gz")
SOURCES = ("auto", "fields", "snapshots", "dumps")
SURFACES = ("packing", "optical")


def _get(cfg: dict, *paths: str):
    for p in paths:
        node = cfg
        for part in p.split("."):
            if not isinstance(node, dict) or part not in node:
                node = None
                break
            node = node[part]
        if node is not None:
            return node
    return None


def _feed_rates(cfg: dict, source: str) -> tuple[float | None, float | None]:
    feed = cfg.get("feed")
    if not isinstance(feed, dict):
        return None, None
    from pydantic import TypeAdapter, ValidationError

    from ..config import FeedConfig, format_validation_error

    try:
        fc = TypeAdapter(FeedConfig).validate_python(feed)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(exc, source)) from None
    try:
        sched = fc.build(Path(source).parent)
    except HeapflowError:
        raise
    return float(sched.initial_rate), float(sched.final_rate)


def feed_arrival_delay(cfg: dict) -> float:
    """Time (s) from the feed change to its arrival on the heap, from a run's resolved
    config: half the ramp of a step schedule plus the fall of a particle released at the
    middle of the insertion slab, ``drop_height + slab_thickness / 2`` above the surface,
    with the insertion speed v0 (t = (sqrt(v0^2 + 2 g H) - v0) / g). 0 when the config has
    no ``[feeder]`` (a run from elsewhere)."""
    fd = cfg.get("feeder") if isinstance(cfg, dict) else None
    if not isinstance(fd, dict) or "drop_height" not in fd:
        return 0.0
    from ..units import parse_quantity

    def si(v, kind):
        return parse_quantity(v, kind) if isinstance(v, str) else float(v)

    H = si(fd["drop_height"], "length") + 0.5 * si(fd.get("slab_thickness", 0.0), "length")
    v0 = si(fd.get("insertion_speed", 0.0), "velocity")
    feed = cfg.get("feed", {})
    ramp = si(feed.get("ramp", 0.0), "time") if feed.get("kind") == "step" else 0.0
    g = STANDARD_GRAVITY
    return 0.5 * ramp + (math.sqrt(v0 * v0 + 2.0 * g * H) - v0) / g


def run_info(rundir: str | Path, run=None, **overrides) -> RunInfo:
    """The :class:`RunInfo` of a run directory: ``run.h5`` attributes, then
    ``config.toml`` (``[geometry]``, ``[feed]``, ``[particles]``), then ``overrides``
    (``width``, ``gap``, ``q1``, ``q2``, ``feed_zone_width``, ``diameter``,
    ``phi_bar_nominal``, ``t_change``; None values are ignored)."""
    rundir = Path(rundir)
    cfg = read_run_config(rundir)
    cfg_path = str((rundir if rundir.is_dir() else rundir.parent) / "config.toml")
    vals: dict = {}
    if run is not None:
        vals.update(width=run.width, gap=run.gap, phi_bar_nominal=run.phi_bar,
                    t_change=run.t_change)
        a = run.attrs
        for key in ("q1", "q2", "feed_zone_width", "diameter"):
            if isinstance(a.get(key), int | float):
                vals[key] = float(a[key])
    for key, paths in {
        "width": ("geometry.width",), "gap": ("geometry.gap",),
        "feed_zone_width": ("geometry.feed_zone_width",),
        "diameter": ("particles.diameter", "particles.d", "particles.mean_diameter"),
        "phi_bar_nominal": ("feeder.phi_bar", "feed.phi_bar", "particles.phi_bar"),
        "t_change": ("feed.t_change",),
    }.items():
        v = _get(cfg, *paths)
        if v is not None and vals.get(key) is None:
            vals[key] = float(v) if not isinstance(v, str) else _parse(v, key, cfg_path)
    q1, q2 = _feed_rates(cfg, cfg_path)
    if vals.get("q1") is None:
        vals["q1"] = q1
    if vals.get("q2") is None:
        vals["q2"] = q2
    vals.update({k: v for k, v in overrides.items() if v is not None})
    need = ("width", "gap", "q1", "q2")
    missing = [k for k in need if vals.get(k) is None]
    if missing:
        raise DataFileError(
            f"{rundir}: cannot tell {', '.join(missing)} (not in run.h5 attributes nor in "
            f"{cfg_path}); pass them as options (--{missing[0].replace('_', '-')})"
        )
    if vals.get("feed_delay") is None:
        vals["feed_delay"] = feed_arrival_delay(cfg)
    known = {"width", "gap", "q1", "q2", "phi_bar_nominal", "feed_zone_width", "diameter",
             "t_change", "feed_delay"}
    return RunInfo(source=str(rundir), **{k: float(v) for k, v in vals.items()
                                           if k in known and v is not None})


def _parse(value: str, key: str, source: str) -> float:
    from ..units import parse_quantity

    kind = {"diameter": "length", "width": "length", "gap": "length",
            "feed_zone_width": "length", "t_change": "time"}.get(key, "dimensionless")
    try:
        return parse_quantity(value, kind, key=key)
    except HeapflowError as exc:
        raise ConfigError(f"{source}: {exc}") from None


def find_dumps(rundir: str | Path) -> list[Path]:
    """LAMMPS dump files in a directory (sorted by name)."""
    rundir = Path(rundir)
    found: set[Path] = set()
    for pat in DUMP_PATTERNS:
        found.update(p for p in rundir.glob(pat) if p.is_file())
    return sorted(found)


def analyze_run(rundir: str | Path, source: str = "auto", window: float | None = 0.05,
                dumps: Sequence[str | Path] | None = None, dt: float | None = None,
                phi_bar: float | str = "measured", progress: bool = False,
                slope_window: float = 0.05, rates: str = "bulk", surface: str = "packing",
                **overrides):
    """Measured fields of one run directory as an xarray Dataset (docs/contracts.md).

    ``source``: ``"fields"`` (the sampled ``/fields`` of run.h5), ``"snapshots"`` (bin the
    particle snapshots), ``"dumps"`` (LAMMPS dump files: ``dumps`` or those found in the
    directory) or ``"auto"`` (the first of these that exists). ``window`` (s): snapshot
    and dump frames are averaged over windows of this length. ``dt`` (s): LAMMPS time
    step, for dumps without ``ITEM: TIME``. Times are shifted by the run's ``t_change``
    (run.h5 attribute or the ``t_change`` override) so that t = 0 is the feed change.
    ``rates``: q1, q2 of h~ and q~, "bulk" or
    "nominal" (:func:`heapflow.analysis.fields.derive_fields`). ``surface``: the definition
    of h, ``"packing"`` (phi falls to phi_bulk/2; default) or ``"optical"`` (the projected
    surface a camera sees through the front wall, :mod:`heapflow.analysis.optical`; needs
    particles: snapshots or dumps; NaN in the columns inside the feed zone, hidden by the
    falling stream; the packing surface is kept as ``surface_height_packing``).
    ``overrides``: see :func:`run_info`.
    """
    if source not in SOURCES:
        raise HeapflowError(f"source: must be one of {', '.join(SOURCES)}, got {source!r}")
    if surface not in SURFACES:
        raise HeapflowError(f"surface: must be one of {', '.join(SURFACES)}, got {surface!r}")
    rundir = Path(rundir)
    if not rundir.exists():
        raise DataFileError(f"{rundir}: run directory not found")
    h5 = run_file_path(rundir)
    dump_files = [Path(p) for p in dumps] if dumps else (
        find_dumps(rundir) if rundir.is_dir() else [])
    if source == "dumps" or (source == "auto" and not h5.is_file() and dump_files):
        if not dump_files:
            raise DataFileError(f"{rundir}: no LAMMPS dump files ({', '.join(DUMP_PATTERNS)})")
        info = run_info(rundir, **overrides)
        frames = DumpFrames(dump_files, dt=dt, t_change=info.t_change)
        info.source = f"{rundir} (LAMMPS dumps: {len(dump_files)} file(s))"
        return _from_frames(frames, info, window, phi_bar, progress, slope_window, rates,
                            surface=surface)
    if not h5.is_file():
        raise DataFileError(f"{h5}: run file not found (and no LAMMPS dumps in {rundir})")
    with open_run(rundir) as run:
        info = run_info(rundir, run=run, **overrides)
        complete = run.attrs.get("complete")
        if source == "auto":
            source = "fields" if run.has_fields and surface == "packing" else "snapshots"
        if source == "fields" and surface != "packing":
            raise DataFileError(f"{run.path}: the {surface} surface needs particles; the "
                                "sampled /fields hold none (use --source snapshots)")
        if source == "fields":
            f = run.read_fields()
            if f is None:
                raise DataFileError(f"{run.path}: no /fields group (try --source snapshots)")
            info.source = f"{run.path} (/fields)"
            if info.diameter is None and run.has_snapshots:
                snap = run.snapshot(-1, include_static=False)
                info.diameter = float(2 * np.mean(snap.radius)) if snap.n else None
            ds = build_fields(f.t - info.t_change, f.x, f.z, f.velocity_x, f.packing_fraction,
                              f.x_surface, f.surface_height, info, phi_bar=phi_bar,
                              slope_window=slope_window, rates=rates)
            ds.attrs["window"] = -1.0 if f.window is None else float(f.window)
            if complete is not None:
                ds.attrs["run_complete"] = int(complete)
            return ds
        if not run.has_snapshots:
            raise DataFileError(f"{run.path}: no /snapshots to analyse")
        if info.diameter is None:
            snap = run.snapshot(-1, include_static=False)
            if snap.n:
                info.diameter = float(2 * np.mean(snap.radius))
        info.source = f"{run.path} (/snapshots)"
        ds = _from_frames(RunSnapshotFrames(run), info, window, phi_bar, progress,
                          slope_window, rates, t_shift=info.t_change, surface=surface)
        if complete is not None:
            ds.attrs["run_complete"] = int(complete)
        return ds


def _from_frames(frames, info: RunInfo, window, phi_bar, progress, slope_window, rates,
                 t_shift: float = 0.0, surface: str = "packing"):
    """Bin particle frames; ``t_shift`` (s) is subtracted from their times (t = 0 at the
    feed change) and windows are counted from it."""
    from .fields import ParticleFields

    if info.diameter is None:
        first = next(iter(frames))
        info.diameter = float(2 * np.mean(first.radius)) if first.radius.size else None
    optical = surface == "optical"
    pf = ParticleFields(frames, info.width, info.gap, window=window, t_origin=t_shift,
                        progress=progress, optical=optical)
    pf.run()
    r = pf.results
    if optical:
        from .optical import mask_feed_zone

        h = mask_feed_zone(r.surface_height_optical, r.x_surface, info.feed_zone_width)
    else:
        h = r.surface_height
    ds = build_fields(r.t - t_shift, r.x, r.z, r.velocity_x, r.packing_fraction, r.x_surface,
                      h, info, phi_bar=phi_bar, slope_window=slope_window, rates=rates,
                      surface=surface,
                      surface_height_packing=r.surface_height if optical else None)
    ds.attrs["phi_bulk"] = r.phi_bulk
    ds.attrs["window"] = -1.0 if window is None else float(window)
    return ds


def analyze_runs(rundirs: Sequence[str | Path], **kw):
    """Ensemble average of :func:`analyze_run` over several run directories."""
    dss = [analyze_run(d, **kw) for d in rundirs]
    if len(dss) == 1:
        return dss[0]
    return ensemble_average(dss, phi_bar=kw.get("phi_bar", "measured"),
                            slope_window=kw.get("slope_window", 0.05),
                            rates=kw.get("rates", "bulk"))
