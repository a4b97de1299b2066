"""The ballistic feed stream on and off, one run after the other (A/B alternated).

    python benchmarks/bench_ballistic.py CONFIG.toml --reps 2 --threads 2 [--json]

Each run is the whole heap run of CONFIG (``run_heap``) with ``feeder.ballistic`` set;
prints the wall time of each run with the time inside the engine's ``advance`` and inside
the feed's insertion (where the stream's decisions run), the engine particle-steps, the
stream's counters, and whether the two runs' run.h5 are bitwise the same (the scene pin's
digest: last snapshot, fields, feed record, static bed). Runs alternate on, off, on, ...
so that a drift of the machine's load hits both.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path


def one_run(config: Path, ballistic: bool, threads: int | None, workdir: Path) -> dict:
    import h5py

    from heapflow.config import read_toml
    from heapflow.engines.numba import NumbaEngine
    from heapflow.heap import run_heap
    from heapflow.heap.feeding import LiveFeed

    data = read_toml(config)
    data.setdefault("feeder", {})["ballistic"] = ballistic
    data.setdefault("run", {})["checkpoint_interval"] = 1e9
    clock = {"advance": 0.0, "insert": 0.0, "psteps": 0, "rebuilds": 0}
    adv, ins = NumbaEngine.advance, LiveFeed.insert

    def advance(self, n):
        t = time.perf_counter()
        clock["psteps"] += n * self.sim.state.n
        out = adv(self, n)
        clock["advance"] += time.perf_counter() - t
        clock["rebuilds"] = self.sim.n_builds
        return out

    def insert(self, *a, **k):
        t = time.perf_counter()
        out = ins(self, *a, **k)
        clock["insert"] += time.perf_counter() - t
        return out

    NumbaEngine.advance, LiveFeed.insert = advance, insert
    out = workdir / f"run_{int(ballistic)}"
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    try:
        run_heap(data, out, progress=False, overwrite=True, threads=threads)
    finally:
        NumbaEngine.advance, LiveFeed.insert = adv, ins
    wall = time.perf_counter() - t0
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from test_scene_pin import run_digest

    with h5py.File(out / "run.h5") as f:
        attrs = {k: (v.item() if hasattr(v, "item") else v) for k, v in f.attrs.items()
                 if k.startswith("ballistic_") or k in ("inserted_count", "n_removed")}
    return {"ballistic": ballistic, "wall_s": wall, "advance_s": clock["advance"],
            "insert_s": clock["insert"], "engine_particle_steps": clock["psteps"],
            "rebuilds": clock["rebuilds"],
            "load_before": load0, "load_after": os.getloadavg()[0],
            "digest": run_digest(out), **attrs}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("config", type=Path)
    ap.add_argument("--reps", type=int, default=2, help="pairs of runs (on, off)")
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--first", choices=("on", "off"), default="on")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    order = (True, False) if args.first == "on" else (False, True)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(args.reps):
            for b in order:
                r = one_run(args.config, b, args.threads, Path(tmp))
                rows.append(r)
                if not args.json:
                    print(f"ballistic {'on ' if b else 'off'}: wall {r['wall_s']:7.1f} s, "
                          f"engine advance {r['advance_s']:7.1f} s, feed insertion "
                          f"{r['insert_s']:6.2f} s, {r['engine_particle_steps']:.4g} "
                          f"engine particle-steps, {r['rebuilds']} list builds, mean in flight "
                          f"{r.get('ballistic_mean_in_flight', 0):.1f}, load "
                          f"{r['load_before']:.2f} -> {r['load_after']:.2f}", flush=True)
    same = len({r["digest"] for r in rows}) == 1
    if args.json:
        print(json.dumps({"runs": rows, "bitwise_same": same}, indent=1))
    else:
        print(f"run.h5 bitwise the same in every run: {same}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
