"""``heapflow demo``: the main job end to end, and ``--quick`` on a shipped run."""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ..io.jsonable import jsonable
from .common import (
    HEAP_30CM_RANGES,
    LIVE_CHECK_CONFIG,
    QUICK_CASES,
    RunFailed,
    _stderr,
    model_rms_line,
    packaged_config,
    shipped_run,
    warn_implausible,
)
from .plans import say_estimate

# --- heapflow demo -------------------------------------------------------------------


def _demo_runs(base, outdir: Path, seeds: int, threads, overwrite: bool, resume: bool,
               progress: bool, echo) -> list[Path]:
    from ..heap import run_heap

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
    from ..analysis.fits import compare_with_model, fit_all, predict_model
    from ..io.atomic import atomic_write_text
    from ..io.netcdf import write_fields
    from ..provenance import with_provenance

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
    from ..errors import ConfigError

    outdir = Path(outdir)
    if resume and overwrite:
        raise ConfigError("--resume and --overwrite exclude each other")
    if resume and not outdir.is_dir():
        raise ConfigError(f"--resume: {outdir} does not exist (nothing to continue; leave "
                          "out --resume to start a new run there)")
    if outdir.exists() and any(outdir.iterdir()) and not (overwrite or resume):
        raise ConfigError(f"{outdir}: exists and is not empty (use --resume or --overwrite)")
    return outdir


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
    from ..analysis.pipeline import analyze_runs
    from ..config import read_toml
    from ..errors import ConfigError
    from ..heap.config import heap_config_from_dict
    from ..io.netcdf import write_fields
    from ..report.figures import make_figures
    from ..report.tables import fit_table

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


def live_check(rundir: Path, threads: int | None = None, progress: bool = True) -> dict:
    """Run the tiny heap of ``data/live_check.toml`` into ``rundir`` on our engine and
    check it: the run completes and the inserted solid volume is the feed schedule's to
    within 5 %. Returns {particles, inserted, volume_ratio, steps, wall (s),
    particle_steps_per_s}; raises :class:`RunFailed` when the check fails."""
    import time

    from ..heap import run_heap
    from ..heap.config import load_heap_config
    from ..io.runstore import open_run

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

    from ..analysis.pipeline import analyze_runs
    from ..errors import ConfigError
    from ..io.netcdf import write_fields
    from ..report.figures import make_figures
    from ..report.tables import fit_table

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
