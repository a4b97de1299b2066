"""Probe used for BENCHMARKS.md ("Kernel designs tried for issue 13"); run from the repo root."""
import sys
import time

from heapflow import bench
from heapflow.dem import set_threads

threads = int(sys.argv[1]) if len(sys.argv) > 1 else 1
set_threads(threads)
sc = bench.make_scene(20000)
sim = bench._our_sim(sc)
sim.run(50)
tr = [0.0]
orig = sim._rebuild


def timed():
    t0 = time.perf_counter()
    orig()
    tr[0] += time.perf_counter() - t0


sim._rebuild = timed
b0 = sim.n_builds
t0 = time.perf_counter()
sim.run(400)
el = time.perf_counter() - t0
rate = sc.n * 400 / el / 1e6
rate_x = sc.n * 400 / (el - tr[0]) / 1e6
print(f"total {el:.3f}s  rebuild {tr[0]:.3f}s ({sim.n_builds - b0} builds)  rate {rate:.2f} M/s"
      f"  rate excl rebuild {rate_x:.2f}")
