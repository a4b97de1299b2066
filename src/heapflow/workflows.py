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

from .errors import HeapflowError
from .io.jsonable import jsonable  # noqa: F401  (public here too)

#: The packaged config of ``heapflow demo`` (a copy of examples/heap_medium.toml).
DEFAULT_CONFIG = "demo_slow_to_fast.toml"

#: The sampled fields of a real 30 cm DEM transition shipped for ``heapflow demo --quick``
#: (heapflow/data/heap_medium: run.h5 and config.toml; data/heap_medium/SOURCE.md says
#: how they were made).
SHIPPED_RUN = "heap_medium"
#: The tiny heap of the quick demo's live DEM check (a few seconds of wall time).
LIVE_CHECK_CONFIG = "live_check.toml"

#: Ranges of the fitted values that the 30 cm heap gives (docs/heap.md, "Heap width",
#: the runs of examples/heap_medium.toml and their fits, widened to allow for analysis
#: settings): the quick demo checks its numbers against them. (low, high, unit).
HEAP_30CM_RANGES = {
    "a_1": (26.5, 29.5, "deg"), "a_w": (28.0, 31.0, "deg"), "a_2": (28.0, 31.0, "deg"),
    "A": (0.01, 0.08, "m^2/s"), "B": (-0.05, -0.005, "m^2/s"),
    "C": (0.05, 0.15, "m^2/s"), "exponent": (0.4, 0.85, "1"),
}


class RunFailed(HeapflowError):
    """A run or an analysis that ran but failed (exit status 1)."""

    exit_status = 1


#: Units of the RMS differences measured - model (:func:`model_rms_line`).
_RMS_UNITS = {"q_dev": "m^2/s", "h_dev": "m", "mean_slope": "deg"}


def packaged_config(name: str = DEFAULT_CONFIG) -> Path:
    """Path of a config shipped inside the package (``heapflow/data``)."""
    return Path(str(resources.files("heapflow") / "data" / name))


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


def _demo_fit(fields, outdir: Path, rundirs: list[Path], echo, extra: dict | None = None):
    """Fits, the moving-front model with the fitted constants, fit.json (with ``extra``
    entries). Returns (fit, model Dataset or None)."""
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
    fit.update(extra or {})
    atomic_write_text(outdir / "fit.json",
                      json.dumps(jsonable(with_provenance(fit)), indent=2) + "\n")
    return fit, model


def _demo_outdir(outdir, overwrite: bool, resume: bool) -> Path:
    from .errors import ConfigError

    outdir = Path(outdir)
    if resume and overwrite:
        raise ConfigError("--resume and --overwrite exclude each other")
    if resume and not outdir.is_dir():
        raise ConfigError(f"--resume: {outdir} does not exist (nothing to continue; leave "
                          "out --resume to start a new run there)")
    if outdir.exists() and any(outdir.iterdir()) and not (overwrite or resume):
        raise ConfigError(f"{outdir}: exists and is not empty (use --resume or --overwrite)")
    return outdir


def warn_implausible(cfg, warn: Callable[[str], Any]) -> None:
    """Send :func:`heapflow.heap.config.heap_config_warnings` of ``cfg`` to ``warn``."""
    from .heap.config import heap_config_warnings

    for line in heap_config_warnings(cfg):
        warn(f"heapflow: warning: {line}")


def _stderr(line: str) -> None:
    import sys

    print(line, file=sys.stderr)


def run_demo(config=None, outdir="runs/demo", seeds: int = 1, threads: int | None = None,
             overwrite: bool = False, resume: bool = False, progress: bool = True,
             echo: Callable[[str], Any] = print, quick: bool = False,
             case: str | None = None) -> dict:
    """The main job, end to end: a reduced-scale feed-rate transition in the DEM (one run
    per seed: seed, seed + 1, ...), the measured fields (ensemble-averaged), the fits (A,
    B, C, front exponent, mean slopes), the moving-front model with the fitted constants,
    the paper's figures and a table of the fitted values beside the paper's.

    ``config``: a heap run config (TOML path; default: the packaged slow-to-fast demo,
    W = 0.3 m). ``quick``: :func:`run_quick_demo` instead (the shipped 30 cm run and a
    live check of a tiny heap; ``case`` picks the shipped run, :data:`QUICK_CASES`).
    ``threads``: DEM threads (default: the config's
    run.threads, else all cores). ``overwrite`` starts over in ``outdir``, ``resume``
    continues interrupted runs. Writes ``outdir/{run_seedN/, fields.nc, model.nc,
    fit.json, figures/}``; ``echo`` receives the progress lines. Returns the fit
    dictionary (also in ``outdir/fit.json``)."""
    from .analysis.pipeline import analyze_runs
    from .config import read_toml
    from .errors import ConfigError
    from .heap.config import heap_config_from_dict
    from .io.netcdf import write_fields
    from .report.figures import make_figures
    from .report.tables import fit_table

    if case is not None and not quick:
        raise ConfigError("--case: picks the shipped run of --quick; give --quick with it")
    if quick:
        if config is not None or seeds != 1 or resume:
            raise ConfigError("--quick: analyses the shipped run; give no CONFIG, --seeds "
                              "or --resume with it")
        return run_quick_demo(outdir, threads=threads, overwrite=overwrite,
                              progress=progress, echo=echo, case=case or "medium")
    config = packaged_config() if config is None else Path(config)
    if seeds < 1:
        raise ConfigError("--seeds: must be >= 1")
    base = heap_config_from_dict(read_toml(config), source=str(config))  # validate first
    warn_implausible(base, _stderr)
    outdir = _demo_outdir(outdir, overwrite, resume)
    outdir.mkdir(parents=True, exist_ok=True)
    say_estimate(base, seeds, threads, echo)

    rundirs = _demo_runs(base, outdir, seeds, threads, overwrite, resume, progress, echo)
    echo("[2/4] measuring fields (surface, flux, slopes, h~, q~, front, mean slope)")
    fields = analyze_runs(rundirs)
    write_fields(fields, outdir / "fields.nc")
    echo("[3/4] fitting A, B, C, front exponent, mean slopes; moving-front model")
    fit, model = _demo_fit(fields, outdir, rundirs, echo)
    echo("[4/4] figures")
    paths = make_figures(fields, outdir / "figures", fit=fit, model=model)
    echo(fit_table(fit, title=f"heapflow demo: {config.name}, {seeds} seed(s)"))
    if "model_rms" in fit:
        echo(model_rms_line(fit["model_rms"]))
    for p in paths:
        echo(f"wrote {p}")
    echo(f"wrote {outdir / 'fields.nc'}, {outdir / 'fit.json'}")
    return fit


# --- heapflow demo --quick -----------------------------------------------------------


@dataclass(frozen=True)
class QuickCase:
    """A shipped run that ``heapflow demo --quick --case NAME`` analyses: its folder in
    heapflow/data (run.h5 with the sampled fields, config.toml, SOURCE.md), how the table
    and the summary name it, how it was made, and the ranges its fitted values must lie
    in ((low, high, unit) per fit key)."""

    folder: str
    title: str
    summary: str
    made_by: str
    ranges: dict


#: The shipped runs of the quick demo (``--case``); ``medium`` is the default.
QUICK_CASES = {
    "medium": QuickCase(
        SHIPPED_RUN, "the shipped 30 cm DEM run (heapflow/data/heap_medium)",
        "the shipped 30 cm run (W = 0.30 m, 11 -> 35 cm^2/s, DEM, seed 1",
        "a 6064 s DEM run made by 'heapflow simulate examples/heap_medium.toml'",
        HEAP_30CM_RANGES),
}


def shipped_run(case: str = "medium") -> Path:
    """The folder of a shipped run (:data:`QUICK_CASES`; default the 30 cm run,
    ``heapflow/data/heap_medium``)."""
    return packaged_config(QUICK_CASES[case].folder)


def live_check(rundir: Path, threads: int | None = None, progress: bool = True) -> dict:
    """Run the tiny heap of ``data/live_check.toml`` into ``rundir`` on our engine and
    check it: the run completes and the inserted solid volume is the feed schedule's to
    within 5 %. Returns {particles, inserted, volume_ratio, steps, wall (s),
    particle_steps_per_s}; raises :class:`RunFailed` when the check fails."""
    import time

    from .heap import run_heap
    from .heap.config import load_heap_config
    from .io.runstore import open_run

    path = packaged_config(LIVE_CHECK_CONFIG)
    cfg = load_heap_config(path)
    t0 = time.perf_counter()
    run_heap(cfg, rundir, progress=progress, overwrite=True, threads=threads)
    wall = time.perf_counter() - t0
    sched = cfg.schedule()
    p = cfg.preparation
    target = (sched.volume(-p.duration, cfg.run.duration) * cfg.geometry.gap
              * cfg.feeder.phi_bar)
    with open_run(rundir) as run:
        inserted = float(run.attrs["inserted_volume"])
        count = int(run.attrs["inserted_count"])
        snaps = list(run.iter_snapshots(include_static=True))
        n_end = int(len(snaps[-1].ids)) if snaps else 0
        complete = bool(run.attrs.get("complete", 0))
    steps = round((p.relax_time + p.duration + cfg.run.duration) / cfg.dt)
    ratio = inserted / target if target > 0 else float("nan")
    rec = {"particles": n_end, "inserted": count, "volume_ratio": ratio, "steps": steps,
           "wall": wall, "particle_steps_per_s": n_end * steps / wall if wall > 0 else None}
    if not complete or not 0.95 <= ratio <= 1.05:
        raise RunFailed(f"live DEM check in {rundir}: run complete {complete}, inserted "
                        f"{ratio:.3f} of the scheduled feed volume (must be 0.95-1.05)")
    return rec


def check_against_30cm(fit: dict, ranges: dict | None = None) -> list[str]:
    """The fitted values outside ``ranges`` (default :data:`HEAP_30CM_RANGES`; one line
    each; [] when all are inside)."""
    bad = []
    for key, (lo, hi, unit) in (HEAP_30CM_RANGES if ranges is None else ranges).items():
        v = (fit.get(key) or {}).get("value")
        if v is None or not math.isfinite(v) or not lo <= v <= hi:
            bad.append(f"{key} = {v} {unit} is outside {lo}..{hi} {unit}")
    return bad


def run_quick_demo(outdir="runs/demo_quick", threads: int | None = None,
                   overwrite: bool = False, progress: bool = True,
                   echo: Callable[[str], Any] = print, case: str = "medium") -> dict:
    """``heapflow demo --quick``: the paper's science from a real DEM run in about a
    minute. A live DEM check of a tiny heap (:func:`live_check`: the engine works on
    this machine), then a shipped run (:func:`shipped_run`; ``case`` names it in
    :data:`QUICK_CASES`: ``medium``, the 30 cm slow-to-fast transition of
    ``heapflow simulate examples/heap_medium.toml``, or ``paper``, the paper's W = 0.69 m
    case) measured, fitted, modelled with the fitted constants and drawn as the paper's
    figures. Writes ``outdir/{live_check/, fields.nc, model.nc, fit.json, figures/}``.
    Every fitted number comes from the shipped run; they are checked against the case's
    ranges, and a value outside them is a :class:`RunFailed` after everything is
    written. Returns the fit."""
    import textwrap

    from .analysis.pipeline import analyze_runs
    from .errors import ConfigError
    from .io.netcdf import write_fields
    from .report.figures import make_figures
    from .report.tables import fit_table

    def say(text: str, indent: str = "") -> None:  # lines of at most 80 columns
        echo("\n".join(textwrap.wrap(text, 80, initial_indent=indent,
                                      subsequent_indent=indent + "    ")))

    if case not in QUICK_CASES:
        raise ConfigError(f"--case: {case!r} is not a shipped run (one of "
                          f"{', '.join(QUICK_CASES)})")
    qc = QUICK_CASES[case]
    outdir = _demo_outdir(outdir, overwrite, False)
    outdir.mkdir(parents=True, exist_ok=True)
    src = shipped_run(case)
    say("[1/4] live DEM check: a 4 cm heap, 0.13 s simulated (the first run after "
        "installing compiles the engine, which is most of this step)")
    live = live_check(outdir / "live_check", threads=threads, progress=progress)
    say(f"ok: {live['particles']} particles, {live['inserted']} inserted "
        f"({live['volume_ratio']:.3f} of the scheduled volume), {live['steps']} steps in "
        f"{live['wall']:.1f} s", indent="      ")
    say(f"[2/4] measuring {qc.summary}; {src})")
    fields = analyze_runs([src])
    write_fields(fields, outdir / "fields.nc")
    echo("[3/4] fitting A, B, C, front exponent, mean slopes; moving-front model")
    fit, model = _demo_fit(fields, outdir, [src], echo,
                           extra={"live_check": live, "case": case})
    echo("[4/4] figures")
    paths = make_figures(fields, outdir / "figures", fit=fit, model=model)
    echo(fit_table(fit, title=f"heapflow demo --quick: {qc.title}"))
    if "model_rms" in fit:
        say(model_rms_line(fit["model_rms"], "moving-front with the fitted A, B"))
    say(f"Every number in the table comes from the shipped run ({qc.made_by}); the live "
        "check above only shows that the engine runs here. The full run on this machine: "
        + ("heapflow demo." if case == "medium" else
           "heapflow simulate examples/heap_paper.toml (hours; docs/paper_case.md)."))
    for p in paths:
        echo(f"wrote {p}")
    echo(f"wrote {outdir / 'fields.nc'}, {outdir / 'fit.json'}")
    bad = check_against_30cm(fit, qc.ranges)
    if bad:
        raise RunFailed(f"quick demo: outside the {case} case's ranges: " + "; ".join(bad))
    say("all of alpha_1, alpha_w, alpha_2, A, B, C and n lie within the "
        + ("30 cm heap's ranges (heapflow.workflows.HEAP_30CM_RANGES)" if case == "medium"
           else f"{case} case's ranges (heapflow.workflows.QUICK_CASES)"))
    return fit


# --- plans and time estimates (heapflow simulate/demo --dry-run) ----------------------


def calibrate(threads: int | None = None, n: int = 2000, steps: int = 300) -> float:
    """Particle-steps per second of our engine on this machine now: ``steps`` steps of the
    benchmark's dense bed of ``n`` particles (:mod:`heapflow.bench`; a few seconds once
    the engine is compiled)."""
    import os

    from .bench import make_scene, run_ours

    threads = threads or os.cpu_count() or 1
    return float(run_ours(make_scene(n), steps, threads)["particle_steps_per_s"])


def calibration_size(plan: dict) -> int:
    """Particles of the calibration bed for a plan: its live particles at the end, in
    thousands, within 2000-10000 (the engine's rate per particle-step depends on the size:
    two threads gain nothing on 2000 particles)."""
    return int(min(10_000, max(2_000, round(plan["live_end"], -3))))


def plan_run(cfg, threads: int | None = None, rate: float | None = None) -> dict:
    """The plan of a heap run: its stages (name, simulated seconds, steps), the particle
    counts (built, at the end, live at the end with static-bed skipping), the live
    particle-steps, and with ``rate`` (particle-steps/s, e.g. :func:`calibrate`) the
    estimated wall time (s). An estimate: the live layer is taken as the top
    ``remove_depth`` under the surface."""
    from .heap.run import particle_budget

    g, p = cfg.geometry, cfg.preparation
    budget = particle_budget(cfg)
    per_area, n0, fed = budget["per_area"], budget["built"], budget["fed"]
    tan = math.tan(math.radians(p.angle))
    sched = cfg.schedule()
    if p.method == "packed":
        first = [("build + relax", p.relax_time)]
    else:
        fill = p.fill_rate or sched.rate(-p.duration)
        first = [("fill (estimate)", min(budget["heap_area"] / fill, p.fill_max_time))]
    stages = [*first, ("q1", p.duration), ("transition", cfg.run.duration)]
    live_cap = (per_area * g.width / math.cos(math.atan(tan)) * cfg.remove_depth
                if cfg.static_bed.enabled else float("inf"))
    work, n = 0.0, n0
    rows = []
    for k, (name, dur) in enumerate(stages):
        steps = dur / cfg.dt
        add = (per_area * sched.volume(-p.duration, 0.0) if name == "q1" else
               fed - per_area * sched.volume(-p.duration, 0.0) if name == "transition"
               else budget["base"])
        mean_n = n + 0.5 * add
        live = mean_n if k == 0 else min(mean_n, live_cap)
        work += steps * live
        n += add
        rows.append({"stage": name, "simulated_s": dur, "steps": round(steps),
                     "live_particles": round(live)})
    out = {"stages": rows, "particles_built": round(n0), "particles_end": round(n),
           "live_end": round(min(n, live_cap)), "particle_steps": work,
           "threads": threads or cfg.run.threads}
    if rate:
        out["rate"] = rate
        out["wall_s"] = work / rate
    return out


def _clock(seconds: float) -> str:
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


def plan_lines(plan: dict, label: str) -> list[str]:
    """Human lines of :func:`plan_run`."""
    lines = [f"plan of {label}:"]
    for r in plan["stages"]:
        lines.append(f"  {r['stage']:<16} {r['simulated_s']:>7.3g} s simulated, "
                     f"{r['steps']:>9} steps, ~{r['live_particles']} live particles")
    lines.append(f"  particles: ~{plan['particles_built']} built, ~{plan['particles_end']} "
                 f"at the end, ~{plan['live_end']} live at the end")
    if "wall_s" in plan:
        lines.append(f"  estimated wall time: about {_clock(plan['wall_s'])} on this "
                     f"machine ({plan['particle_steps']:.2g} live particle-steps at "
                     f"{plan['rate']:.3g} particle-steps/s, measured just now)")
    return lines


def default_sections_note(config) -> list[str]:
    """A line when a config file leaves out [geometry] or [feed]: the run is then the
    paper's full-size case, which a user who wrote an (almost) empty file may not expect."""
    from .config import read_toml

    if not isinstance(config, str | Path):
        return []
    data = read_toml(config)
    absent = [k for k in ("geometry", "feed") if k not in data]
    if not absent:
        return []
    return [f"note: {config} sets no [{'] or ['.join(absent)}]: the paper's defaults are used "
            "(W = 0.69 m, T = 12 mm, 11 -> 35 cm^2/s; `heapflow simulate CONFIG --dry-run` "
            "prints the plan)"]


def say_estimate(cfg, runs: int, threads, echo, min_particle_steps: float = 1e9) -> None:
    """Before a long run: "about 40 min on this machine" from a short calibration (only
    when the run has at least ``min_particle_steps`` live particle-steps)."""
    plan = plan_run(cfg, threads)
    if plan["particle_steps"] * runs < min_particle_steps:
        return
    rate = calibrate(threads, n=calibration_size(plan))
    total = plan["particle_steps"] * runs / rate
    echo(f"estimated wall time: about {_clock(total)} on this machine for {runs} run(s) "
         f"(~{plan['particles_end']} particles each; from a calibration just now)")


def dry_run(config=None, *, quick: bool = False, seeds: int = 1, threads: int | None = None,
            calibration: bool = True, case: str = "medium") -> list[str]:
    """The plan of ``heapflow simulate``/``demo`` without running it: stages, particle
    counts and (``calibration``) the estimated wall time. Returns the lines."""
    from .heap.config import load_heap_config

    lines = []
    if quick:
        cfg = load_heap_config(packaged_config(LIVE_CHECK_CONFIG))
        plan = plan_run(cfg, threads)
        rate = calibrate(threads, n=calibration_size(plan)) if calibration else None
        lines += plan_lines(plan_run(cfg, threads, rate), "the quick demo's live DEM check "
                            "(data/live_check.toml)")
        lines.append(f"then: fields, fits, model and figures of {QUICK_CASES[case].title} "
                     f"({shipped_run(case)}; seconds)")
        return lines
    path = packaged_config() if config is None else Path(config)
    cfg = load_heap_config(path)
    warn_implausible(cfg, _stderr)
    plan = plan_run(cfg, threads)
    if calibration:
        plan = plan_run(cfg, threads, calibrate(threads, n=calibration_size(plan)))
    label = f"{path.name}" + (f", {seeds} seeds" if seeds > 1 else "")
    lines += plan_lines(plan, label)
    if seeds > 1 and "wall_s" in plan:
        lines.append(f"  all {seeds} seeds: about {_clock(plan['wall_s'] * seeds)}")
    return lines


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
    from .errors import ConfigError

    if resume and overwrite:
        raise ConfigError("--resume and --overwrite exclude each other")
    if resume and not Path(output).is_dir():
        raise ConfigError(f"--resume: {output} does not exist (nothing to continue; leave "
                          "out --resume to start a new run there)")
    _warn_config_file(config)
    if engine == "lammps":
        from .backends.lammps import run_lammps

        return run_lammps(config, output, np=np, resume=resume, overwrite=overwrite,
                          progress=progress, launcher=launcher)
    if engine not in ("heapflow", "cuda"):
        raise ConfigError(f"--engine: {engine!r} is not 'heapflow', 'cuda' or 'lammps'")
    if launcher is not None:
        raise ConfigError("--launcher: only with --engine lammps")
    from .heap import run_heap

    if not resume:
        from .heap.config import load_heap_config
        from .heap.run import check_memory

        cfg = load_heap_config(config)
        check_memory(cfg)  # before the calibration: a heap that cannot fit is not timed
        for line in default_sections_note(config):
            _stderr(line)
        say_estimate(cfg, 1, threads, _stderr)
    return run_heap(config, output, progress=progress, resume=resume, overwrite=overwrite,
                    threads=threads, engine="cuda" if engine == "cuda" else "numba")


def _warn_config_file(config) -> None:
    """Plausible-range warnings of a heap config file (nothing if it does not load: the
    run reports that itself)."""
    from .heap.config import load_heap_config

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
    from .errors import ConfigError, DataFileError
    from .heap.steady import steady_state_from_store
    from .io.runstore import open_run, read_run_config, run_file_path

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

    from .errors import ConfigError, DataFileError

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
    width, gap, diameter, feed_zone_width (m), phi_bar, rates, surface, progress; and
    ``cg`` (gauss | lucy), ``cg_width`` (m): coarse-grained fields, several runs
    averaged, :func:`heapflow.analysis.cg.analyze_runs_cg`). Written compressed to the netCDF file
    ``output`` when given; returns the Dataset."""
    from .analysis.pipeline import analyze_runs
    from .errors import HeapflowError
    from .io.netcdf import write_fields

    if options.get("dumps") and len(rundirs) > 1:
        raise HeapflowError("--dump: give one run directory with explicit dump files")
    cg, cg_width = options.pop("cg", None), options.pop("cg_width", None)
    if cg:  # coarse-grained fields (heapflow.analysis.cg) instead of the paper's bins
        from .analysis.cg import analyze_runs_cg

        ds = analyze_runs_cg(list(rundirs), cg, cg_width, **options)
    else:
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
               ci: str = "formal", model=None, fit_range=None) -> dict:
    """Fit q = -A dh/dx + B (``method``: deming | ols_q_on_slope | ols_slope_on_q; all are
    computed; ``deming_ratio``: var(q)/var(dh/dx) in (m^2/s)^2, default from the
    frame-to-frame noise), x_f = sqrt(C t), the front exponent and the mean slopes of the
    fields file ``fields``, with ``confidence`` intervals (``ci``: formal | bootstrap).
    ``model``: a model fields file, or "auto" (the moving-front model with the fitted A,
    B and the measured angles), to compare with: RMS of q~, h~, mean slope in
    ``fit["model_rms"]``. ``fit_range`` (m, m): the x range of the angle and flux-slope
    fits instead of the analysis's (the impact zone found in the data). Writes JSON
    (numbers with units, :func:`heapflow.report.tables.fit_json`) to ``output`` when
    given; returns the fit."""
    from .analysis.fits import compare_with_model, fit_all
    from .io.atomic import atomic_write_text
    from .io.netcdf import read_fields
    from .provenance import with_provenance

    ds = read_fields(fields, required=("surface_height", "h_dev", "x_front", "mean_slope"))
    fit = fit_all(ds, confidence=confidence, method=method, deming_ratio=deming_ratio,
                  include_feed_zone=include_feed_zone, ci=ci, fit_range=fit_range)
    from .analysis.pipeline import incomplete_run_note

    note = incomplete_run_note(ds)
    if note:
        fit["incomplete_run"] = note
    mds = _model_against(ds, fit, model)
    if mds is not None:
        fit["model_rms"] = compare_with_model(ds, mds)
        fit["model_rms"]["model"] = ("moving-front (heapflow.model.solve)" if model == "auto"
                                     else str(model))
    if output is not None:
        from .report.tables import fit_json

        atomic_write_text(output, json.dumps(with_provenance(fit_json(fit)), indent=2) + "\n")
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


def _model_warnings(cfg, overrides: dict) -> None:
    """Plausible-range warnings of a model run: W and the feed rates, named by the option
    when one set them."""
    from .heap.config import plausibility_warnings

    feed = cfg.feed
    rates = [(k, getattr(feed, k)) for k in ("q1", "q2", "rate", "rate_a", "rate_b")
             if isinstance(getattr(feed, k, None), float)]
    lines = plausibility_warnings(width=("--width" if overrides.get("width") is not None
                                         else "geometry.width", cfg.geometry.width))
    for k, q in rates:
        key = f"--{k}" if overrides.get(k) is not None else f"feed.{k}"
        lines += plausibility_warnings(flux=(key, q))
    for line in lines:
        _stderr(f"heapflow: warning: {line}")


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
    _model_warnings(cfg, overrides or {})
    for path, suffix in ((output, ".nc"), (plot, ".png")):
        if path is not None and Path(path).suffix.lower() != suffix:
            raise ConfigError(f"{path}: expected a {suffix} file name")
    from .io.atomic import check_output_path

    for path in (output, plot):
        if path is not None:
            check_output_path(path)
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
