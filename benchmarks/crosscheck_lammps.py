"""Cross-check of our engine against LAMMPS on the same transition (several seeds each).

Runs the scene ``--scene`` with each engine and seed into ``--out``/<engine>_s<seed> (an
existing complete run is reused; an incomplete one is resumed), then measures each run
with the analysis pipeline (``heapflow analyze`` + ``heapflow fit``) and prints a table:
surface angles alpha_1, alpha_w, alpha_2, the flux-slope constants A, B and the front
constants C (the paper's d/2 front) and C_tip (the wedge tip), per run and as mean +-
standard deviation per engine, and (for two engines) the difference of the means against
the pooled run-to-run spread with Welch's t-test (``heapflow.analysis.compare_sets``).
Scenes (each with its preparation fixed here, so that runs made at different times stay
one experiment even if the examples change):

- ``small``: ``examples/heap_small.toml`` (W = 10 cm), packed at 28 deg, 0.4 s at q1;
- ``medium``: ``examples/heap_medium.toml`` (W = 30 cm, where C is measurable), packed at
  27.5 deg, 2 s at q1 (the protocol of runs/heap_medium_b). Both engines skip the static
  bed there (the config's default), or a LAMMPS seed costs ~2 h on this machine.

    python benchmarks/crosscheck_lammps.py --engines lammps heapflow --seeds 1 2 3
    python benchmarks/crosscheck_lammps.py --scene medium --np 2 --seeds 1 \
        --duration 1.2 --t-max 1.2
    python benchmarks/crosscheck_lammps.py --scene medium --engines heapflow lammps \
        --seeds 1 2 3 --measure-only --t-max 1.2     # the table of docs/lammps.md
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


# Each scene's example and its own preparation (see the module docstring).
SCENES = {
    "small": ("heap_small.toml", {"angle": 28.0, "duration": 0.4}),
    "medium": ("heap_medium.toml", {"angle": 27.5, "duration": 2.0, "steady_window": 0.5}),
}


def config(seed: int, duration: float | None, scene: str = "small") -> dict:
    from heapflow.config import read_toml

    example, preparation = SCENES[scene]
    cfg = read_toml(ROOT / "examples" / example)
    cfg["preparation"].update(preparation)
    cfg["run"]["seed"] = seed
    if duration is not None:
        cfg["run"]["duration"] = duration
    return cfg


def complete(rundir: Path) -> bool:
    try:
        from heapflow.io.runstore import open_run

        with open_run(rundir) as run:
            return int(run.attrs.get("complete", 0)) == 1
    except Exception:
        return False


def run_one(engine: str, seed: int, out: Path, np_ranks: int, duration,
            scene: str = "small") -> Path:  # fmt: skip
    rundir = out / f"{engine}_s{seed}"
    if complete(rundir):
        return rundir
    cfg = config(seed, duration, scene)
    resume = (rundir / "config.toml").is_file()
    if engine == "lammps":
        from heapflow.backends.lammps import run_lammps

        run_lammps(cfg, rundir, np=np_ranks, progress=False, resume=resume,
                   overwrite=not resume)
    else:
        from heapflow.heap import run_heap

        run_heap(cfg, rundir, progress=False, resume=resume, overwrite=not resume)
    return rundir


def measure(rundir: Path, t_max: float | None = None) -> dict:
    """The fitted figures of one run; with ``t_max`` (s) only its windows up to then (a
    longer run measured as if it had stopped there)."""
    from heapflow.analysis.fits import fit_all
    from heapflow.analysis.pipeline import analyze_run

    ds = analyze_run(rundir)
    if t_max is not None:
        ds = ds.sel(t=slice(None, t_max))
    fit = fit_all(ds)
    row = {k: fit[k]["value"] for k in ("A", "B", "a_1", "a_w", "a_2")}
    for key in ("C", "C_tip"):
        val = fit.get(key)
        row[key] = val.get("value", float("nan")) if isinstance(val, dict) else float("nan")
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--engines", nargs="+", default=["lammps", "heapflow"])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--scene", choices=sorted(SCENES), default="small")
    ap.add_argument("--out", type=Path, default=None,
                    help="default: runs/crosscheck (small), runs/crosscheck_medium (medium)")
    ap.add_argument("--np", type=int, default=1, dest="np_ranks")
    ap.add_argument("--duration", type=float, default=None,
                    help="run.duration after the change (s); default: the example's")
    ap.add_argument("--measure-only", action="store_true")
    ap.add_argument("--t-max", type=float, default=None,
                    help="measure every run only up to this time after the change (s)")
    args = ap.parse_args(argv)
    if args.out is None:
        args.out = ROOT / "runs" / ("crosscheck" if args.scene == "small"
                                    else f"crosscheck_{args.scene}")
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    for engine in args.engines:
        for seed in args.seeds:
            rundir = args.out / f"{engine}_s{seed}"
            if not args.measure_only:
                run_one(engine, seed, args.out, args.np_ranks, args.duration, args.scene)
            if complete(rundir):
                r = measure(rundir, args.t_max)
                r.update(engine=engine, seed=seed)
                rows.append(r)
                print(json.dumps(r), flush=True)
    keys = [("a_1", "deg", 1), ("a_w", "deg", 1), ("a_2", "deg", 1), ("A", "cm^2/s", 1e4),
            ("B", "cm^2/s", 1e4), ("C", "cm^2/s", 1e4), ("C_tip", "cm^2/s", 1e4)]
    print("\n| engine | runs | " + " | ".join(f"{k} ({u})" for k, u, _ in keys) + " |")
    print("|---|---|" + "---|" * len(keys))
    for engine in args.engines:
        sel = [r for r in rows if r["engine"] == engine]
        if not sel:
            continue
        cells = []
        for k, _, scale in keys:
            v = np.array([r[k] for r in sel], dtype=float) * scale
            if not np.isfinite(v).any():
                cells.append("n/a")
                continue
            sd = np.nanstd(v, ddof=1) if np.isfinite(v).sum() > 1 else float("nan")
            cells.append(f"{np.nanmean(v):.3g} +- {sd:.2g}")
        print(f"| {engine} | {len(sel)} | " + " | ".join(cells) + " |")
    if len(args.engines) == 2:
        print_agreement(rows, args.engines, keys)
    return 0


def print_agreement(rows, engines, keys) -> None:
    """The difference of the two engines' means against the run-to-run spread
    (heapflow.analysis.compare_sets: pooled sd, Welch's t-test)."""
    from heapflow.analysis import compare_sets

    a, b = ([r for r in rows if r["engine"] == e] for e in engines)
    cmp = compare_sets(a, b, [k for k, _, _ in keys])
    print(f"\n| quantity | {engines[0]} - {engines[1]} | pooled sd | diff / sd | "
          "Welch p | within the spread |")
    print("|---|---|---|---|---|---|")
    for k, unit, scale in keys:
        c = cmp[k]
        verdict = {True: "yes", False: "no", None: "n/a"}[c["agree"]]
        print(f"| {k} ({unit}) | {c['diff'] * scale:.3g} | {c['pooled_sd'] * scale:.2g} | "
              f"{c['ratio']:.2f} | {c['p']:.2f} | {verdict} |")


if __name__ == "__main__":
    sys.exit(main())
