"""The study's plan: every run, its config, what it waits for, its simulated seconds and
its cost, and what branching from shared preparations saves.

A study of rates R, transitions P (ordered pairs) and seeds S has, per (rate, seed), one
*preparation* (the base heap prepared at q1 and run one time step past the change, so
that its checkpoint at t = 0 is kept) and, branched from it
(:func:`heapflow.heap.run.branch_run`), every transition that starts from that rate and
the steady continuation at it. Without branching every transition and steady run would
prepare its own heap. All runs share one box height and one insertion interval (the
largest box and the shortest interval any of them needs), which makes a branch bit for bit
the run its config gives from the start.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field

from ..config import to_toml_dict
from ..errors import ConfigError
from ..workflows.plans import clock
from .config import StudyConfig


@dataclass
class PlannedRun:
    """One run of the study: ``name`` (its folder under DIR/runs/), ``kind`` (prepare,
    transition or steady), the rates q1, q2 (m^2/s), the seed, the heap ``config`` (a
    resolved dict), ``after`` (the preparation it branches from, or None),
    ``simulated_s`` (s) and ``particle_steps`` (live particle-steps, the cost)."""

    name: str
    kind: str
    q1: float
    q2: float
    seed: int
    config: dict
    after: str | None
    simulated_s: float
    particle_steps: float

    @property
    def transition(self) -> str | None:
        """The transition's name without the seed (``q11_to_q35``), the steady run's
        (``steady_q11``); None for a preparation."""
        return None if self.kind == "prepare" else self.name.rsplit("_s", 1)[0]


@dataclass
class StudyPlan:
    """The runs in dependency order (preparations first), and the cost of the same study
    without branching (``unbranched``: runs, simulated_s, particle_steps)."""

    study: StudyConfig
    runs: list[PlannedRun]
    unbranched: dict
    height: float
    interval_steps: int
    seeds: list[int] = field(default_factory=list)

    def by_name(self) -> dict[str, PlannedRun]:
        return {r.name: r for r in self.runs}

    def simulated_s(self) -> float:
        return sum(r.simulated_s for r in self.runs)

    def particle_steps(self) -> float:
        return sum(r.particle_steps for r in self.runs)

    def transitions(self) -> list[str]:
        """The transitions' and steady runs' names (without seeds), in plan order."""
        return list(dict.fromkeys(r.transition for r in self.runs if r.kind != "prepare"))


def rate_label(q: float) -> str:
    """``11`` for 11 cm^2/s (``1p5`` for 1.5)."""
    return f"{q * 1e4:.6g}".replace(".", "p")


def _pairs(study: StudyConfig) -> list[tuple[float, float]]:
    st = study.study
    rates = st.rates
    if len(set(rates)) != len(rates):
        raise ConfigError(f"{study.source}: study.rates: a rate is given twice")
    if st.transitions == "all":
        return [(a, b) for a in rates for b in rates if a != b]
    if st.transitions == "none":
        return []
    out = []
    for q1, q2 in st.transitions:
        for q in (q1, q2):
            if not any(math.isclose(q, r, rel_tol=1e-9) for r in rates):
                raise ConfigError(f"{study.source}: study.transitions: {q * 1e4:g} cm^2/s "
                                  "is not one of study.rates")
        if math.isclose(q1, q2, rel_tol=1e-9):
            raise ConfigError(f"{study.source}: study.transitions: {q1 * 1e4:g} -> "
                              f"{q2 * 1e4:g} cm^2/s is no transition (steady = true runs it)")
        out.append((next(r for r in rates if math.isclose(q1, r, rel_tol=1e-9)),
                    next(r for r in rates if math.isclose(q2, r, rel_tol=1e-9))))
    if len(set(out)) != len(out):
        raise ConfigError(f"{study.source}: study.transitions: a transition is given twice")
    return out


def _run_dict(base: dict, q1: float, q2: float, seed: int, duration: float, ramp: float,
              threads: int) -> dict:
    d = copy.deepcopy(base)
    d["feed"] = {"kind": "step", "q1": q1, "q2": q2, "t_change": 0.0, "ramp": ramp}
    d["run"]["seed"] = int(seed)
    d["run"]["duration"] = float(duration)
    d["run"]["threads"] = int(threads)
    return d


def _stage_work(plan: dict) -> dict[str, float]:
    """Live particle-steps per stage of :func:`heapflow.workflows.plan_run`."""
    return {r["stage"]: r["steps"] * r["live_particles"] for r in plan["stages"]}


def plan_study(study: StudyConfig) -> StudyPlan:
    """The runs of ``study`` (:class:`StudyPlan`), every config resolved and checked
    (a bad combination is a one-line error naming the key before anything runs)."""
    from ..heap.config import heap_config_from_dict
    from ..heap.run import resolve_config
    from ..workflows import plan_run

    data, src = study.base_config()
    base = heap_config_from_dict(data, source=src)
    st = study.study
    ramp = st.ramp if st.ramp is not None else (
        base.feed.ramp if getattr(base.feed, "kind", "") == "step" else 0.2)
    duration = st.duration if st.duration is not None else base.run.duration
    steady_duration = st.steady_duration if st.steady_duration is not None else duration
    base_d = to_toml_dict(base)
    threads = study.resources.threads
    seeds = study.seed_list()
    pairs = _pairs(study)
    branches = [(q1, q2, duration) for q1, q2 in pairs]
    if st.steady:
        branches += [(q, q, steady_duration) for q in st.rates]
    if not branches:
        raise ConfigError(f"{study.source}: study: no transitions and steady = false: "
                          "nothing to run")
    # one box and one insertion interval for every run (see the module docstring)
    full = []
    for q1, q2, dur in branches:
        try:
            full.append(resolve_config(_run_dict(base_d, q1, q2, seeds[0], dur, ramp,
                                                 threads)))
        except ConfigError as exc:
            raise ConfigError(f"{study.source}: study.rates: {q1 * 1e4:g} -> {q2 * 1e4:g} "
                              f"cm^2/s: {exc}") from None
    height = max(c.geometry.height for c in full)
    interval = min(c.feeder.interval_steps for c in full)
    base_d["geometry"]["height"] = height
    base_d["feeder"]["interval_steps"] = interval
    dt = full[0].dt
    runs: list[PlannedRun] = []
    unbranched = {"runs": 0, "simulated_s": 0.0, "particle_steps": 0.0}
    starts = [q for q in st.rates if any(b[0] == q for b in branches)]
    for seed in seeds:
        for q in starts:
            prep = resolve_config(_run_dict(base_d, q, q, seed, dt, ramp, threads))
            pw = _stage_work(plan_run(prep))
            prep_s = sum(r["simulated_s"] for r in plan_run(prep)["stages"])
            name = f"prepare_q{rate_label(q)}_s{seed}"
            runs.append(PlannedRun(name, "prepare", q, q, seed, to_toml_dict(prep), None,
                                   prep_s, sum(pw.values())))
            for q1, q2, dur in (b for b in branches if b[0] == q):
                cfg = resolve_config(_run_dict(base_d, q1, q2, seed, dur, ramp, threads))
                pl = plan_run(cfg)
                work = _stage_work(pl)
                kind = "steady" if q1 == q2 else "transition"
                bname = (f"steady_q{rate_label(q1)}_s{seed}" if kind == "steady" else
                         f"q{rate_label(q1)}_to_q{rate_label(q2)}_s{seed}")
                runs.append(PlannedRun(bname, kind, q1, q2, seed, to_toml_dict(cfg), name,
                                       dur, work["transition"]))
                unbranched["runs"] += 1
                unbranched["simulated_s"] += sum(r["simulated_s"] for r in pl["stages"])
                unbranched["particle_steps"] += sum(work.values())
    runs.sort(key=lambda r: r.kind != "prepare")  # stable: preparations first
    return StudyPlan(study, runs, unbranched, height, interval, seeds)


#: Wall seconds to start one run's subprocess (interpreter, imports, the engine's cached
#: kernels) and to finish it (the final checkpoint, run.h5 compacted): the tiny study's
#: runs took 13-25 s of wall for 1-2 s of engine work (BENCHMARKS.md, "Study").
RUN_START_S = 11.0


def plan_lines(plan: StudyPlan, rate: float | None = None, workers: int = 1) -> list[str]:
    """The dry run's lines (at most 80 columns): the runs in dependency order with their
    simulated seconds and cost, the totals with and without branching, and with ``rate``
    (particle-steps/s of one run's threads on this machine) the estimated wall time with
    ``workers`` runs at once."""
    # the columns as wide as the longest name (a table row stays within 80 columns)
    wn = max([3] + [len(r.name) for r in plan.runs])
    wa = max([5] + [len(r.after or "-") for r in plan.runs])
    n_prep = sum(r.kind == "prepare" for r in plan.runs)
    n_tr = sum(r.kind == "transition" for r in plan.runs)
    n_st = sum(r.kind == "steady" for r in plan.runs)
    lines = [f"study {plan.study.source}:",
             f"  {len(plan.runs)} runs = {n_prep} preparations + {n_tr} transitions + {n_st} "
             f"steady, seeds {plan.seeds}",
             f"  one box for all: height {plan.height:.4g} m, an insertion every "
             f"{plan.interval_steps} steps",
             f"  {'#':>3} {'run':<{wn}} {'after':<{wa}} {'simulated':>10} {'part.-steps':>11}"
             + ("  est. wall" if rate else "")]
    for k, r in enumerate(plan.runs, 1):
        est = f"  {clock(r.particle_steps / rate):>9}" if rate else ""
        lines.append(f"  {k:>3} {r.name:<{wn}} {r.after or '-':<{wa}} {r.simulated_s:>8.4g} s "
                     f"{r.particle_steps:>11.3g}{est}")
    ub = plan.unbranched
    sim, work = plan.simulated_s(), plan.particle_steps()
    lines.append(f"  with branching:    {len(plan.runs):>3} runs, {sim:>9.4g} s simulated, "
                 f"{work:.3g} particle-steps")
    lines.append(f"  without branching: {ub['runs']:>3} runs, {ub['simulated_s']:>9.4g} s "
                 f"simulated, {ub['particle_steps']:.3g} particle-steps")
    if ub["particle_steps"] > 0:
        lines.append(f"  branching saves {ub['simulated_s'] - sim:.4g} s simulated "
                     f"({100 * (1 - sim / ub['simulated_s']):.0f} %) and "
                     f"{100 * (1 - work / ub['particle_steps']):.0f} % of the particle-steps")
    if rate:
        serial = work / rate + RUN_START_S * len(plan.runs)
        prep = max((r.particle_steps for r in plan.runs if r.kind == "prepare"), default=0)
        longest = max((r.particle_steps for r in plan.runs if r.kind != "prepare"),
                      default=0)
        wall = max(serial / max(workers, 1), (prep + longest) / rate + 2 * RUN_START_S)
        lines.append(f"  estimated wall time: about {clock(wall)} with {workers} run(s) at "
                     f"once ({clock(serial)} one after another; {rate:.3g} particle-steps/s "
                     f"per run, measured just now, plus {RUN_START_S:.0f} s to start each run)")
    import textwrap

    return [w for ln in lines for w in (textwrap.wrap(ln, 80, subsequent_indent="    ")
                                        if len(ln) > 80 else [ln])]
