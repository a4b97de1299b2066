"""DEM engine vs LAMMPS: a dense granular bed avalanching in a quasi-2D box (12 mm gap,
d = 2 mm +-10%, the paper's contact parameters, dt = t_c/40), N of about 5k, 20k, 80k,
our engine on 1 and 2 threads and LAMMPS (gran/hooke/history, fix wall/gran) on 1 and 2
MPI ranks, same particles, same dt. Prints a markdown table (particle-steps per second,
ratio, memory per particle: our engine's arrays, LAMMPS's own per-rank allocation figure
on one rank) and the JIT compile times (cold cache and warm cache).

Run under the benchmark lock:
    flock /tmp/heapflow-bench.lock python benchmarks/bench_engine.py [--n 5000 20000 80000]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

from heapflow.bench import make_scene, run_lammps_mpi, run_ours

STEPS = {5000: 1000, 20000: 400, 80000: 150}

COMPILE_SNIPPET = """
import time
t = time.perf_counter()
import numpy as np
from heapflow.dem import Material, Simulation, State, box_walls
st = State.from_arrays(np.array([[2e-3, 2e-3, 2e-3], [4.5e-3, 2e-3, 2e-3]]), 1e-3, density=2500.0)
sim = Simulation(st, Material(), box_walls([0, 0, 0], [1e-2, 1e-2, 1e-2]))
sim.run(10)
print(time.perf_counter() - t)
"""


def compile_times() -> tuple[float, float]:
    """Seconds from import to the first 10 steps, with an empty numba cache and then with
    the cache it left (fresh processes)."""
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        out = []
        for _ in range(2):
            r = subprocess.run([sys.executable, "-c", COMPILE_SNIPPET], env=env,
                               capture_output=True, text=True, check=True)  # fmt: skip
            out.append(float(r.stdout.strip().splitlines()[-1]))
    return out[0], out[1]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, nargs="+", default=[5000, 20000, 80000])
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--no-lammps", action="store_true")
    ap.add_argument("--json", help="also write the raw results here")
    args = ap.parse_args(argv)
    rows = []
    for n in args.n:
        scene = make_scene(n)
        steps = STEPS.get(n, max(100, int(5e6 / n)))
        for k in args.workers:
            ours = run_ours(scene, steps, k)
            lm = None if args.no_lammps else run_lammps_mpi(scene, steps, k)
            rows.append((n, k, steps, ours, lm))
            ps = ours["particle_steps_per_s"]
            ratio = "" if lm is None else f"{ps / lm['particle_steps_per_s']:.2f}"
            print(f"n={n} workers={k}: ours {ours['particle_steps_per_s'] / 1e6:.2f} M/s"
                  + ("" if lm is None else f", LAMMPS {lm['particle_steps_per_s'] / 1e6:.2f} M/s,"
                     f" ratio {ratio}"), flush=True)  # fmt: skip
    cold, warm = compile_times()
    print()
    print("| N | threads / ranks | steps | heapflow (M particle-steps/s) |"
          " LAMMPS (M particle-steps/s) | ratio | memory per particle heapflow / LAMMPS (kB) |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for n, k, steps, ours, lm in rows:
        lms = "-" if lm is None else f"{lm['particle_steps_per_s'] / 1e6:.2f}"
        ps = ours["particle_steps_per_s"]
        rat = "-" if lm is None else f"{ps / lm['particle_steps_per_s']:.2f}"
        lmem = "-" if lm is None or "bytes_per_particle" not in lm else (
            f"{lm['bytes_per_particle'] / 1e3:.2f}")
        print(f"| {n} | {k} | {steps} | {ours['particle_steps_per_s'] / 1e6:.2f} | {lms} | {rat} |"
              f" {ours['bytes_per_particle'] / 1e3:.2f} / {lmem} |")  # fmt: skip
    print(f"\nJIT: first 10 steps after import {cold:.1f} s with an empty cache, {warm:.1f} s "
          "from the cache")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"rows": [dict(n=n, workers=k, steps=s, ours=o, lammps=lm)
                                for n, k, s, o, lm in rows],
                       "compile_cold_s": cold, "compile_warm_s": warm}, f, indent=1)  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
