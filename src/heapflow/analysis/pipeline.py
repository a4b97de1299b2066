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
from ..io.rundir import RunDir
from ..io.runstore import open_run, read_run_config, run_file_path
from ..units import STANDARD_GRAVITY
from .base import DumpFrames, RunSnapshotFrames
from .fields import RunInfo, build_fields, ensemble_average
from .surface import (
    REFERENCE_WINDOW,
    local_slope,  # noqa: F401  (re-exported for convenience)
)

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
    cfg_path = str(RunDir(rundir if rundir.is_dir() else rundir.parent).config)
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
    if overrides.get("feed_delay") is not None:
        delay_src = "given (--feed-delay)"
    elif isinstance(cfg.get("feeder"), dict) and "drop_height" in cfg["feeder"]:
        vals["feed_delay"] = feed_arrival_delay(cfg)
        delay_src = (f"from {cfg_path}: half the feed ramp plus the fall from the insertion "
                     "plane")
    else:
        vals["feed_delay"] = 0.0
        delay_src = ("unknown, taken as 0 (no [feeder] in a config.toml beside the data; "
                     "give --feed-delay)")
    known = {"width", "gap", "q1", "q2", "phi_bar_nominal", "feed_zone_width", "diameter",
             "t_change", "feed_delay"}
    return RunInfo(source=str(rundir), feed_delay_source=delay_src,
                   **{k: float(v) for k, v in vals.items() if k in known and v is not None})


def _parse(value: str, key: str, source: str) -> float:
    from ..units import parse_quantity

    kind = {"diameter": "length", "width": "length", "gap": "length",
            "feed_zone_width": "length", "t_change": "time", "dt": "time"}.get(
        key, "dimensionless")
    try:
        return parse_quantity(value, kind, key=key)
    except HeapflowError as exc:
        raise ConfigError(f"{source}: {exc}") from None


def mean_diameter(radius) -> float | None:
    """The mean particle diameter 2 <r> (m) of a frame's radii; None for no particles."""
    radius = np.asarray(radius, dtype=float)
    return float(2 * np.mean(radius)) if radius.size else None


def snapshot_diameter(run) -> float | None:
    """The mean diameter of the live particles of a run store's last snapshot (the
    diameter an analysis takes when neither the config nor an option gives one)."""
    return mean_diameter(run.snapshot(-1, include_static=False).radius)


def find_dumps(rundir: str | Path) -> list[Path]:
    """LAMMPS dump files in a directory, recognised by their content whatever their
    names (``d.*.gz``, ``dump.*``, ``*.lammpstrj``, ...), else in its ``lammps/``
    folder; sorted by name (:class:`heapflow.analysis.dumpset.DumpSeries` orders the
    frames by time)."""
    from .dumpset import dumps_in

    return dumps_in(Path(rundir))


def run_settings(rundir: str | Path, run=None) -> dict:
    """The time step and the preparation a run used, as field attributes: ``time_step``
    (s), ``time_step_tc`` (t_c / dt) and ``preparation`` (one line); from the resolved
    config run.h5 carries (``run``: the open :class:`~heapflow.io.runstore.RunFile`), else
    from config.toml; {} when there is neither."""
    import json

    cfg = {}
    if run is not None and "config" in run.attrs:
        try:
            cfg = json.loads(str(run.attrs["config"]))
        except ValueError:
            cfg = {}
    if not cfg:
        cfg = read_run_config(rundir)
    dt, tc = _get(cfg, "run.dt"), _get(cfg, "contact.collision_time")
    out = {}
    if isinstance(dt, int | float):
        out["time_step"] = float(dt)
        if isinstance(tc, int | float) and dt > 0:
            out["time_step_tc"] = float(tc) / float(dt)
    p = cfg.get("preparation") or {}
    if p:
        method = p.get("method", "packed")
        if method == "packed":
            surface = p.get("surface", "plane")
            shape = (f"a plane at {p.get('angle')} deg" if surface == "plane"
                     else f"the steady surface of {surface}")
            text = (f"packed heap, {shape}, lattice compaction {p.get('compaction', 'random')}"
                    f", {p.get('relax_time')} s settling")
        else:
            text = f"filled from an empty box at {p.get('fill_rate') or 'q1'}"
        out["preparation"] = f"{text}, then {p.get('duration')} s at q1"
    return out


def _dump_dt(dt: float | None, rundir: Path) -> float | None:
    """The time step for dumps without ``ITEM: TIME``: ``dt``, else ``[run] dt`` of the
    config beside them."""
    if dt is not None:
        return dt
    v = _get(read_run_config(rundir), "run.dt")
    if v is None:
        return None
    return _parse(v, "dt", str(RunDir(rundir).config)) if isinstance(v, str) else float(v)


def analyze_run(rundir: str | Path, source: str = "auto", window: float | None = 0.05,
                dumps: Sequence[str | Path] | None = None, dt: float | None = None,
                phi_bar: float | str = "measured", progress: bool = False,
                slope_window: float = 0.05, rates: str = "bulk", surface: str = "packing",
                reference_window: float = REFERENCE_WINDOW,
                fit_range: tuple[float, float] | None = None, units: str | None = None,
                feed_side: str = "auto", **overrides):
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
    ``reference_window`` (s): the reference state h(x, 0) is the mean surface of the
    frames in the last ``reference_window`` s before the change (at least 3 frames);
    ``fit_range`` (m, m): the x range of the angle fits instead of the impact zone found
    in the data (:func:`heapflow.analysis.fields.derive_fields`). Dumps are ordered by
    the time read from each frame (:mod:`heapflow.analysis.dumpset`); their units are
    their ``ITEM: UNITS``, else ``units`` (LAMMPS's style names: si, cgs, micro, nano,
    metal, real), else si, and positions outside the heap's box stop the analysis with
    one line naming the likely unit problem. ``overrides``: see
    :func:`run_info` (``feed_delay`` (s) among them).
    """
    derive_kw = {"reference_window": reference_window, "fit_range": fit_range}
    if source not in SOURCES:
        raise HeapflowError(f"source: must be one of {', '.join(SOURCES)}, got {source!r}")
    if surface not in SURFACES:
        raise HeapflowError(f"surface: must be one of {', '.join(SURFACES)}, got {surface!r}")
    rundir = Path(rundir)
    if not rundir.exists():
        raise DataFileError(f"{rundir}: run directory not found")
    chunks = overrides.pop("chunks", None)  # fix ave/chunk file: {"path", "ave", "norm"}
    h5 = run_file_path(rundir)
    dump_files = [Path(p) for p in dumps] if dumps else (
        find_dumps(rundir) if rundir.is_dir() else [])
    if source == "dumps" or (source == "auto" and not h5.is_file() and dump_files):
        if not dump_files:
            raise DataFileError(f"{rundir}: no LAMMPS dump files ({', '.join(DUMP_PATTERNS)})")
        info = run_info(rundir, **overrides)
        frames = DumpFrames(dump_files, dt=_dump_dt(dt, rundir), t_change=info.t_change,
                            units=units)
        frames.series.check_box(info.width, info.gap)
        frames.series.check_damage(-reference_window)
        side, why = _feed_side(frames.series, feed_side, info.width)
        info.source = (f"{rundir} (LAMMPS dumps: {len(dump_files)} file(s), units "
                       f"{frames.series.units})")
        bins = dict(window=window, phi_bar=phi_bar, progress=progress,
                    slope_window=slope_window, rates=rates, surface=surface)
        ds = _dump_fields(frames, info, rundir, chunks, bins, derive_kw)
        ds.attrs.update(feed_side=side, feed_side_source=why)
        return ds
    if chunks:
        raise DataFileError(f"--chunks {chunks['path']}: the surface comes from LAMMPS dumps "
                            f"and {rundir} has none to read (give the dumps, or --source "
                            "dumps)")
    if not h5.is_file():
        raise DataFileError(f"{h5}: run file not found (and no LAMMPS dumps in {rundir})")
    with open_run(rundir) as run:
        info = run_info(rundir, run=run, **overrides)
        complete = run.attrs.get("complete")
        from ..heap.health import run_health_notes

        health = run_health_notes(run.attrs)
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
                info.diameter = snapshot_diameter(run)
            ds = build_fields(f.t - info.t_change, f.x, f.z, f.velocity_x, f.packing_fraction,
                              f.x_surface, f.surface_height, info, phi_bar=phi_bar,
                              slope_window=slope_window, rates=rates, **derive_kw)
            ds.attrs["window"] = -1.0 if f.window is None else float(f.window)
            ds.attrs["flux_time_average"] = (
                f"sampled by the run: u and phi averaged over its window of "
                f"{ds.attrs['window']:g} s before q is formed")
            if complete is not None:
                ds.attrs["run_complete"] = int(complete)
            if health:
                ds.attrs["run_health"] = "\n".join(health)
            ds.attrs.update(run_settings(rundir, run))
            return ds
        if not run.has_snapshots:
            raise DataFileError(f"{run.path}: no /snapshots to analyse")
        if info.diameter is None:
            info.diameter = snapshot_diameter(run)
        info.source = f"{run.path} (/snapshots)"
        ds = _from_frames(RunSnapshotFrames(run), info, window, phi_bar, progress,
                          slope_window, rates, t_shift=info.t_change, surface=surface,
                          derive_kw=derive_kw)
        if complete is not None:
            ds.attrs["run_complete"] = int(complete)
        if health:
            ds.attrs["run_health"] = "\n".join(health)
        ds.attrs.update(run_settings(rundir, run))
        return ds


def _dump_fields(frames, info: RunInfo, rundir: Path, chunks: dict | None, bins: dict,
                 derive_kw: dict):
    """The fields of a dump series (``frames``: DumpFrames): binned (``bins``: window,
    phi_bar, progress, slope_window, rates, surface), or with ``chunks`` u and phi from a
    fix ave/chunk file (:func:`heapflow.analysis.dumpset.fields_from_chunks`); with the
    series' notes (frames, damage, atom types) among the attributes."""
    if chunks:
        from .dumpset import fields_from_chunks

        if bins["surface"] != "packing":
            raise DataFileError(f"--chunks {chunks['path']}: with the packing surface only "
                                "(the chunk file holds no particles)")
        rho = _get(read_run_config(rundir), "particles.density")
        ds = fields_from_chunks(
            frames.series, chunks, info, None if rho is None else float(rho),
            progress=bins["progress"], phi_bar=bins["phi_bar"],
            slope_window=bins["slope_window"], rates=bins["rates"], **derive_kw)
    else:
        ds = _from_frames(frames, info, bins["window"], bins["phi_bar"], bins["progress"],
                          bins["slope_window"], bins["rates"], surface=bins["surface"],
                          derive_kw=derive_kw)
    ser = frames.series
    ds.attrs.update(frames=ser.summary(), frame_interval=ser.interval,
                    frame_gaps=len(ser.gaps), frame_time_source=ser.time_source)
    if ser.damage_note():
        ds.attrs["frame_damage"] = ser.damage_note()
    if ser.types_note():
        ds.attrs["atom_types"] = ser.types_note()
    return ds


def _from_frames(frames, info: RunInfo, window, phi_bar, progress, slope_window, rates,
                 t_shift: float = 0.0, surface: str = "packing", derive_kw=None):
    """Bin particle frames; ``t_shift`` (s) is subtracted from their times (t = 0 at the
    feed change) and windows are counted from it. ``derive_kw``: more options of
    :func:`heapflow.analysis.fields.derive_fields`."""
    from .fields import ParticleFields

    if info.diameter is None:
        info.diameter = mean_diameter(next(iter(frames)).radius)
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
                      surface_height_packing=r.surface_height if optical else None,
                      **(derive_kw or {}))
    ds.attrs["phi_bulk"] = r.phi_bulk
    ds.attrs["window"] = -1.0 if window is None else float(window)
    ds.attrs.update(time_average_note(r.frames_per_window, window))
    return ds


def time_average_note(frames_per_window, window: float | None) -> dict:
    """Attributes saying how the flux was averaged in time: ``frames_per_window`` (the
    median count) and ``flux_time_average``, a sentence. Frames in one window are summed
    before u and phi (and so q) are formed, which is the time average of the paper's
    0.05 s windows when there are several; with one frame per window q is instantaneous
    and the sentence says so."""
    n = np.asarray(frames_per_window, dtype=int)
    med = int(np.median(n)) if n.size else 0
    if window is None:
        note = ("not time-averaged: every frame is its own sample (no window), so u, phi "
                "and q are instantaneous")
    elif med >= 2:
        note = (f"u and phi averaged over the frames of each {window:g} s window "
                f"(median {med}, {int(n.min())}..{int(n.max())}) before q is formed")
    else:
        note = (f"not time-averaged: the frames are no denser than the {window:g} s window "
                f"(median {med} per window), so q is from single instantaneous frames "
                "(noisier; write dumps more often than the window to average)")
    return {"frames_per_window": med, "flux_time_average": note}


def analyze_runs(rundirs: Sequence[str | Path], **kw):
    """Fields of the runs among ``rundirs`` (:func:`analyze_run` each); several runs: their
    ensemble average. ``rundirs`` may hold run directories, folders of dumps, dump files
    and globs (:func:`heapflow.analysis.dumpset.resolve_inputs`: each folder is one run,
    loose files and globs together one run); with ``dumps`` given, the one run directory
    whose dumps they are."""
    from .dumpset import resolve_inputs

    if kw.get("dumps"):
        dss = [analyze_run(d, **kw) for d in rundirs]
    else:
        dss = []
        for r in resolve_inputs(rundirs, kw.get("source", "auto")):
            if r.kind == "store":
                dss.append(analyze_run(r.path, **kw))
            else:
                opts = dict(kw, source="dumps", dumps=r.dumps)
                dss.append(analyze_run(r.config_dir or r.path, **opts))
    if len(dss) == 1:
        return dss[0]
    if kw.get("chunks"):
        raise DataFileError("--chunks: one fix ave/chunk file belongs to one run; analyse "
                            "the runs one at a time")
    return ensemble_average(dss, phi_bar=kw.get("phi_bar", "measured"),
                            slope_window=kw.get("slope_window", 0.05),
                            rates=kw.get("rates", "bulk"),
                            reference_window=kw.get("reference_window", REFERENCE_WINDOW),
                            fit_range=kw.get("fit_range"))


def parse_fit_range(text: str | None) -> tuple[float, float] | None:
    """``--fit-range X0:X1`` (lengths, bare numbers in m, e.g. ``"4 cm:10 cm"`` or
    ``"0.04:0.1"``) as (x0, x1) in m; None stays None."""
    if text is None:
        return None
    from ..units import parse_option

    parts = str(text).split(":")
    if len(parts) != 2:
        raise HeapflowError(f"--fit-range: expected X0:X1 (e.g. '4 cm:10 cm'), got {text!r}")
    lo, hi = (parse_option(p.strip(), "length", "--fit-range") for p in parts)
    if not (0 <= lo < hi):
        raise HeapflowError(f"--fit-range: need 0 <= X0 < X1, got {lo:g} m:{hi:g} m")
    return float(lo), float(hi)


def _feed_side(series, feed_side: str, width: float) -> tuple[str, str]:
    """The feed side of a dump series (``feed_side``: auto | left | right) and why; a
    heap fed at x = W is mirrored (x -> W - x, vx -> -vx) so that every formula of the
    paper, written for a feed at x = 0, applies unchanged."""
    if feed_side not in ("auto", "left", "right"):
        raise HeapflowError(f"--feed-side: must be auto, left or right, got {feed_side!r}")
    if feed_side == "auto":
        side, why = series.detect_feed_side(width)
    else:
        side, why = feed_side, "given (--feed-side)"
    if side == "right":
        series.mirror_width = float(width)
        why += "; mirrored (x -> W - x, vx -> -vx) so that the feed is at x = 0"
    return side, why


def incomplete_run_note(ds) -> str | None:
    """A line when the analysed run had not reached its end (still running, or stopped
    before it): up to which time it was read. None for a complete run or dumps."""
    if int(ds.attrs.get("run_complete", 1)) != 0:
        return None
    t = ds["t"].values if "t" in ds.coords or "t" in ds else []
    upto = f"up to t = {float(t[-1]):.4g} s" if len(t) else "before its first sample"
    return (f"warning: the run is not complete (still running, or stopped before its end): "
            f"analysed {upto}")


def mu_of_i_note(ds) -> str:
    """One line on the flowing layer's mu(I) (:mod:`heapflow.analysis.rheology`)."""
    from ..errors import HeapflowError
    from .rheology import fit_mu_of_i, flowing_layer_points

    try:
        pts = flowing_layer_points(ds)
        fit = fit_mu_of_i(pts)
    except HeapflowError as exc:
        return f"mu(I): {exc}"
    i_lo, i_hi = np.percentile(pts.I, [5, 95])
    return (f"mu(I) of the flowing layer: {pts.n} node-times, I {i_lo:.2g}..{i_hi:.2g}, "
            f"mu_s = {fit.mu_s:.3f}" + (f", mu_2 = {fit.mu_2:.3f}, I_0 = {fit.I_0:.3g}"
                                        if fit.constrained else
                                        " (mu_2, I_0 not pinned down by this I range)"))


def analysis_notes(ds, width: int = 80) -> list[str]:
    """What the analysis chose, for the ``analyze`` output (lines of at most ``width``
    columns): the frames read (order, interval, gaps), how the flux was averaged in time,
    the reference state, the impact zone and the angle-fit range, and the feed delay."""
    import textwrap

    a = ds.attrs
    out = []
    note = incomplete_run_note(ds)
    if note:
        out.append(note)
    out.extend(str(a.get("run_health", "")).splitlines())
    if "frames" in a:
        out.append(f"frames: {a['frames']}")
    if "frame_damage" in a:
        out.append(str(a["frame_damage"]))
    if "atom_types" in a:
        out.append(str(a["atom_types"]))
    if "chunk_damage" in a:
        out.append(str(a["chunk_damage"]))
    if "contact_source" in a:
        out.append(str(a["contact_source"]))
    if "friction_coefficient" in ds:
        out.append(mu_of_i_note(ds))
    if "flux_time_average" in a:
        out.append(f"flux: {a['flux_time_average']}")
    if "reference_frames" in a:
        out.append(f"reference h(x, 0): mean of {int(a['reference_frames'])} surface(s) at "
                   f"t = {a['reference_t_first']:.4g}..{a['reference_t_last']:.4g} s "
                   f"(window {a['reference_window']:g} s before the change, >= 3 frames; "
                   "no frame after t = 0)")
    if "fit_x_min" in a:
        out.append(f"angle fits over x = {100 * a['fit_x_min']:.3g}..{100 * a['fit_x_max']:.3g}"
                   f" cm ({a['fit_range_source']}); impact zone ends at "
                   f"{100 * a['impact_zone_end']:.3g} cm")
    if "feed_side" in a:
        out.append(f"feed side: {a['feed_side']}, {a['feed_side_source']} (--feed-side "
                   "overrides)")
    if "feed_delay" in a:
        out.append(f"feed delay: {a['feed_delay']:.4g} s, "
                   f"{a.get('feed_delay_source') or 'from the fields'}")
    return [w for line in out for w in textwrap.wrap(line, width, subsequent_indent="    ")]
