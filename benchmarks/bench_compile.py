"""numba compile time of the DEM engine: a fresh Python process imports heapflow.dem and runs
a tiny simulation (two spheres in a walled box, 10 steps, one overlap query), first with an
empty numba cache (cold: every kernel is compiled) and then with the cache it left (cached
start: the kernels are loaded from disk).

    python benchmarks/bench_compile.py [--repeat 1] [--json]

Prints the seconds from the start of the import to the end of the run (measured inside the
child process) for the cold and the cached start. To measure another checkout, put its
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
import numpy as np
import heapflow
from heapflow.dem import Material, Simulation, State, box_walls
st = State.from_arrays(np.array([[2e-3, 2e-3, 2e-3], [3.9e-3, 2e-3, 2.2e-3]]), 1e-3,
                       density=2500.0)
sim = Simulation(st, Material(), box_walls([0, 0, 0], [1e-2, 1e-2, 1e-2]))
sim.run(10)
sim.overlaps([[5e-3, 5e-3, 5e-3]], 1e-3)
print(heapflow.__file__)
print(time.perf_counter() - t)
"""


def start_times() -> tuple[float, float, str]:
    """(cold s, cached s, heapflow's path) from two fresh processes sharing a new cache."""
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        out = []
        for _ in range(2):
            r = subprocess.run([sys.executable, "-c", SNIPPET], env=env,
                               capture_output=True, text=True, check=True)  # fmt: skip
            lines = r.stdout.strip().splitlines()
            out.append((float(lines[-1]), lines[-2]))
    return out[0][0], out[1][0], out[0][1]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=1, help="cold/cached pairs to run")
    ap.add_argument("--json", action="store_true", help="print one JSON object per pair")
    args = ap.parse_args(argv)
    for _ in range(args.repeat):
        cold, cached, path = start_times()
        if args.json:
            print(json.dumps({"cold_s": cold, "cached_s": cached, "heapflow": path}),
                  flush=True)  # fmt: skip
        else:
            print(f"cold {cold:.2f} s, cached {cached:.2f} s ({path})", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
