"""LAMMPS backend benchmark: the same heap on 1 and 2 MPI ranks, and our engine beside it.

For each width W the scene of ``examples/heap_small.toml`` (d = 2 mm +-10 %, T = 12 mm,
t_c = 1e-4 s, dt = t_c/40, the packed heap at 28 deg, feed 11 -> 35 cm^2/s) runs for a
short stretch (``--sim-time`` of simulated time: the built heap with the feed on), once
per engine setting, each in a fresh run directory:

* LAMMPS through :func:`heapflow.backends.lammps.run_lammps` with ``--np`` ranks;
* our engine (:func:`heapflow.heap.run_heap`) with and without static-bed skipping,
  with ``--threads`` threads (unless ``--no-ours``).

Reported: particles, wall time of the stepping loop (the runs' own ``wall_used``),
simulated seconds per wall second, wall seconds per simulated second, particle-steps per
second, and LAMMPS/ours. Nothing here is a test; run it under the benchmark lock:

    flock /tmp/heapflow-bench.lock python benchmarks/bench_lammps.py --width 0.1 0.2

Cost per simulated second of a built heap is the cost of developed flow to within the
spread of contact counts (every particle is integrated either way in LAMMPS).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def scene_config(width: float, sim_time: float, static_bed: bool) -> dict:
    from heapflow.config import read_toml

    cfg = read_toml(ROOT / "examples" / "heap_small.toml")
    half = 0.5 * sim_time
    cfg["geometry"]["width"] = width
    cfg["preparation"].update(relax_time=0.0, duration=half, steady_window=half)
    cfg["run"]["duration"] = half
    cfg["sampling"] = {"window": half, "interval": min(0.005, half),
                       "snapshot_interval": 0.0}
    cfg["static_bed"] = {"enabled": static_bed}
    cfg["feed"]["ramp"] = min(0.2, 0.5 * half)
    return cfg


def wall_used(rundir: Path, name: str) -> float:
    from heapflow.io.checkpoint import read_checkpoint

    _, _, meta = read_checkpoint(rundir / "checkpoint" / name)
    return float(meta["wall_used"])


def particles(rundir: Path) -> int:
    from heapflow.io.runstore import open_run

    with open_run(rundir) as run:
        return run.snapshot(-1).n


def bench_lammps(width, sim_time, np_ranks, workdir: Path) -> dict:
    from heapflow.backends.lammps import run_lammps
    from heapflow.heap.run import resolve_config

    cfg = resolve_config(scene_config(width, sim_time, static_bed=False))
    out = workdir / f"lammps_w{width}_np{np_ranks}"
    t0 = time.perf_counter()
    run_lammps(cfg, out, np=np_ranks, progress=False, overwrite=True)
    total = time.perf_counter() - t0
    wall = wall_used(out, "lammps_state.h5")
    return {"engine": f"lammps np={np_ranks}", "width": width, "wall": wall,
            "total": total, "n": particles(out), "steps": round(sim_time / cfg.dt),
            "sim_time": sim_time}


def bench_ours(width, sim_time, threads, static_bed, workdir: Path) -> dict:
    from heapflow.heap import run_heap
    from heapflow.heap.run import resolve_config

    cfg = resolve_config(scene_config(width, sim_time, static_bed=static_bed))
    out = workdir / f"ours_w{width}_sb{int(static_bed)}"
    t0 = time.perf_counter()
    run_heap(cfg, out, progress=False, overwrite=True, threads=threads)
    total = time.perf_counter() - t0
    wall = wall_used(out, "state.h5")
    label = f"heapflow {threads} thr" + (" +skip" if static_bed else "")
    return {"engine": label, "width": width, "wall": wall, "total": total,
            "n": particles(out), "steps": round(sim_time / cfg.dt), "sim_time": sim_time}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--width", type=float, nargs="+", default=[0.1])
    ap.add_argument("--sim-time", type=float, default=0.02,
                    help="simulated seconds per run (default 0.02)")
    ap.add_argument("--np", type=int, nargs="+", default=[1, 2], dest="np_list")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--no-ours", action="store_true")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    workdir = Path(tempfile.mkdtemp(prefix="bench_lammps_"))
    rows = []
    try:
        for w in args.width:
            for n in args.np_list:
                rows.append(bench_lammps(w, args.sim_time, n, workdir))
            if not args.no_ours:
                for sb in (False, True):
                    rows.append(bench_ours(w, args.sim_time, args.threads, sb, workdir))
    finally:
        shutil.rmtree(workdir, ignore_errors=True)
    for r in rows:
        r["wall_per_sim_s"] = r["wall"] / r["sim_time"]
        r["particle_steps_per_s"] = r["n"] * r["steps"] / r["wall"]
    if args.json:
        json.dump(rows, sys.stdout, indent=1)
        print()
        return 0
    print("| W (m) | engine | particles | wall s / simulated s | particle-steps/s |"
          " vs LAMMPS np=2 |")
    print("|---|---|---|---|---|---|")
    for w in args.width:
        ref = [r for r in rows if r["width"] == w and r["engine"] == "lammps np=2"]
        for r in (x for x in rows if x["width"] == w):
            ratio = (f"{ref[0]['wall'] / r['wall']:.2f}x" if ref else "-")
            print(f"| {w:g} | {r['engine']} | {r['n']} | {r['wall_per_sim_s']:.0f} | "
                  f"{r['particle_steps_per_s']:.3g} | {ratio} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
