"""Bounded-heap benchmark: our heap scene at several widths, with and without static-bed
skipping.

For each width W the scene of ``examples/heap_small.toml`` (d = 2 mm +-10 %, T = 12 mm,
t_c = 1e-4 s, dt = t_c/40, packed heap at 28 deg, feed 11 -> 35 cm^2/s) is built, settled
and fed at q1 for ``--warmup`` simulated seconds, then timed for ``--time`` simulated
seconds (feed, sampling, skipping and all). Reported per setting: live particles
(active / frozen) and the total including the static record, simulated seconds per wall
second, wall seconds per simulated second, and live particle-steps per second.

Not a test. Run it under the benchmark lock:

    flock /tmp/heapflow-bench.lock python benchmarks/bench_heap.py --width 0.1 0.2 --threads 1

``--json`` prints one JSON object per setting. The LAMMPS comparison of the same scene is
``benchmarks/bench_lammps.py`` (it runs this scene through both engines).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def scene(width: float, warmup: float, timed: float, skipping: bool) -> dict:
    from heapflow.config import read_toml

    cfg = read_toml(ROOT / "examples" / "heap_small.toml")
    cfg["geometry"]["width"] = width
    cfg["preparation"].update(relax_time=0.005, duration=warmup + timed,
                              steady_window=warmup + timed)
    cfg["run"]["duration"] = 0.01
    cfg["run"]["checkpoint_interval"] = 1e9
    cfg["sampling"]["snapshot_interval"] = 0.0
    cfg.setdefault("static_bed", {})["enabled"] = skipping
    return cfg


def advance_to(run, step: int) -> None:
    """Run the scene's event loop up to ``step`` (events only on their own steps)."""
    while run.step < step:
        nxt = run.next_event()
        stop = min(nxt, step)
        run.engine.advance(stop - run.step)
        if run.step == nxt:
            run.run_events()


def bench(width, warmup, timed, skipping, threads, workdir: Path) -> dict:
    import numpy as np

    from heapflow import dem
    from heapflow.engines.numba import NumbaEngine
    from heapflow.heap.feeding import LiveFeed
    from heapflow.heap.run import prepare_rundir, resolve_config
    from heapflow.heap.scene import HeapScene

    if threads:
        dem.set_threads(threads)
    cfg = resolve_config(scene(width, warmup, timed, skipping))
    rundir = workdir / f"w{width}_{int(skipping)}"
    prepare_rundir(rundir, overwrite=True)
    feed = LiveFeed(cfg, np.random.Generator(np.random.PCG64(cfg.run.seed)),
                    cfg.box_height(cfg.schedule()))
    run = HeapScene(cfg, rundir, NumbaEngine, feed)
    t_build = time.perf_counter()
    run.start_new()
    n_built = run.engine.counters()["live"]
    t_build = time.perf_counter() - t_build
    s_warm = feed.n_relax + int(round(warmup / run.dt))
    t0 = time.perf_counter()
    advance_to(run, s_warm)
    t_warm = time.perf_counter() - t0
    s_end = s_warm + int(round(timed / run.dt))
    psteps = 0
    active = []
    t0 = time.perf_counter()
    while run.step < s_end:
        nxt = run.next_event()
        stop = min(nxt, s_end)
        c = run.engine.counters()
        n = c["live"]
        active.append(n - c["frozen"])
        psteps += n * (stop - run.step)
        run.engine.advance(stop - run.step)
        if run.step == nxt:
            run.run_events()
    wall = time.perf_counter() - t0
    c = run.engine.counters()
    nf, n_live = c["frozen"], c["live"]
    return {
        "width": width, "skipping": skipping, "threads": threads or dem.get_threads(),
        "built": n_built, "live": n_live, "frozen": nf, "active": n_live - nf,
        "removed": run.n_removed, "total": n_live + run.n_removed,
        "mean_active": sum(active) / max(len(active), 1),
        "timed_sim_s": timed, "wall_s": wall, "sim_s_per_wall_s": timed / wall,
        "wall_s_per_sim_s": wall / timed, "particle_steps_per_s": psteps / wall,
        "warmup_wall_s": t_warm, "build_wall_s": t_build,
        "load_average": os.getloadavg()[0],
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--width", type=float, nargs="+", default=[0.1, 0.2])
    ap.add_argument("--warmup", type=float, default=0.02, help="simulated s before timing")
    ap.add_argument("--time", type=float, default=0.01, help="simulated s timed")
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--no-skip", action="store_true", help="only runs without skipping")
    ap.add_argument("--skip-only", action="store_true", help="only runs with skipping")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    modes = [True, False]
    if args.no_skip:
        modes = [False]
    if args.skip_only:
        modes = [True]
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_heap_") as tmp:
        for w in args.width:
            for skip in modes:
                r = bench(w, args.warmup, args.time, skip, args.threads, Path(tmp))
                rows.append(r)
                if args.json:
                    print(json.dumps(r), flush=True)
                else:
                    print(f"W = {w:5.2f} m  skipping={str(skip):5}  live {r['live']:7d} "
                          f"(active {r['active']:7d}, frozen {r['frozen']:7d}), total "
                          f"{r['total']:7d}  {r['sim_s_per_wall_s']:.2e} sim-s/wall-s  "
                          f"{r['wall_s_per_sim_s']:9.1f} wall-s per sim-s  "
                          f"{r['particle_steps_per_s']:.3g} particle-steps/s  "
                          f"(load {r['load_average']:.1f})", flush=True)
    if not args.json and len(modes) == 2:
        for w in args.width:
            a = next(r for r in rows if r["width"] == w and r["skipping"])
            b = next(r for r in rows if r["width"] == w and not r["skipping"])
            print(f"W = {w:5.2f} m  speed-up from skipping: "
                  f"{b['wall_s_per_sim_s'] / a['wall_s_per_sim_s']:.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
