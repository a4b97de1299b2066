"""Plans and time estimates (``heapflow simulate/demo --dry-run``)."""

from __future__ import annotations

import math
from pathlib import Path

from .common import (
    LIVE_CHECK_CONFIG,
    QUICK_CASES,
    _stderr,
    packaged_config,
    shipped_run,
    warn_implausible,
)

# --- plans and time estimates (heapflow simulate/demo --dry-run) ----------------------


def calibrate(threads: int | None = None, n: int = 2000, steps: int = 300) -> float:
    """Particle-steps per second of our engine on this machine now: ``steps`` steps of the
    benchmark's dense bed of ``n`` particles (:mod:`heapflow.bench`; a few seconds once
    the engine is compiled)."""
    import os

    from ..bench import make_scene, run_ours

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
    from ..heap.run import particle_budget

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


def clock(seconds: float) -> str:
    """A duration for people: ``40 s``, ``12 min``, ``3.5 h``."""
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
        lines.append(f"  estimated wall time: about {clock(plan['wall_s'])} on this "
                     f"machine ({plan['particle_steps']:.2g} live particle-steps at "
                     f"{plan['rate']:.3g} particle-steps/s, measured just now)")
    return lines


def default_sections_note(config) -> list[str]:
    """A line when a config file leaves out [geometry] or [feed]: the run is then the
    paper's full-size case, which a user who wrote an (almost) empty file may not expect."""
    from ..config import read_toml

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
    echo(f"estimated wall time: about {clock(total)} on this machine for {runs} run(s) "
         f"(~{plan['particles_end']} particles each; from a calibration just now)")


def dry_run(config=None, *, quick: bool = False, seeds: int = 1, threads: int | None = None,
            calibration: bool = True, case: str = "medium") -> list[str]:
    """The plan of ``heapflow simulate``/``demo`` without running it: stages, particle
    counts and (``calibration``) the estimated wall time. Returns the lines."""
    from ..heap.config import load_heap_config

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
        lines.append(f"  all {seeds} seeds: about {clock(plan['wall_s'] * seeds)}")
    return lines
