"""numba compile time of the DEM engine: a fresh Python process imports heapflow.dem and runs
a tiny simulation (two spheres in a walled box, 10 steps, one overlap query), first with an
empty numba cache (cold: every kernel is compiled) and then with the cache it left (cached
start: the kernels are loaded from disk).

    python benchmarks/bench_compile.py [--repeat 1] [--json]

Prints the seconds from the start of the import to the end of the run (measured inside the
child process: wall clock, and the process's CPU time, which a shared machine disturbs
less) for the cold and the cached start. To measure another checkout, put its
``src`` first on PYTHONPATH (``PYTHONPATH=/tmp/base/src python benchmarks/bench_compile.py``).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

SNIPPET = """
import time
t = time.perf_counter()
c = time.process_time()
import numpy as np
import heapflow
from heapflow.dem import Material, Simulation, State, box_walls
st = State.from_arrays(np.array([[2e-3, 2e-3, 2e-3], [3.9e-3, 2e-3, 2.2e-3]]), 1e-3,
                       density=2500.0)
sim = Simulation(st, Material(), box_walls([0, 0, 0], [1e-2, 1e-2, 1e-2]))
sim.run(10)
sim.overlaps([[5e-3, 5e-3, 5e-3]], 1e-3)
print(heapflow.__file__)
print(time.perf_counter() - t, time.process_time() - c)
"""


def start_times() -> dict:
    """Wall and CPU seconds of a cold and a cached start (two fresh processes sharing a new
    numba cache), and the path of the heapflow they imported."""
    res = {}
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for name in ("cold", "cached"):
            r = subprocess.run([sys.executable, "-c", SNIPPET], env=env,
                               capture_output=True, text=True, check=True)  # fmt: skip
            lines = r.stdout.strip().splitlines()
            wall, cpu = (float(x) for x in lines[-1].split())
            res[name + "_s"] = wall
            res[name + "_cpu_s"] = cpu
            res["heapflow"] = lines[-2]
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=1, help="cold/cached pairs to run")
    ap.add_argument("--json", action="store_true", help="print one JSON object per pair")
    args = ap.parse_args(argv)
    for _ in range(args.repeat):
        r = start_times()
        if args.json:
            print(json.dumps(r), flush=True)
        else:
            print(f"cold {r['cold_s']:.2f} s (CPU {r['cold_cpu_s']:.2f} s), cached "
                  f"{r['cached_s']:.2f} s (CPU {r['cached_cpu_s']:.2f} s) ({r['heapflow']})",
                  flush=True)  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
