"""Probe used for BENCHMARKS.md ("Kernel designs tried for issue 13"); run from the repo root."""
import sys
import time

from heapflow import bench
from heapflow.dem import set_threads

threads = int(sys.argv[1])
set_threads(threads)
sc = bench.make_scene(20000)
res = {}
for _rnd in range(2):
    for f in (0.1, 0.2, 0.3, 0.4, 0.6):
        sim = bench._our_sim(sc)
        rmax = float(sim.state.radius.max())
        sim.skin = f * rmax
        sim.run(50)
        b0 = sim.n_builds
        t0 = time.perf_counter()
        sim.run(400)
        el = time.perf_counter() - t0
        res.setdefault(f, []).append((sc.n * 400 / el / 1e6, sim.n_builds - b0, sim.npairs / sc.n))
for f, v in res.items():
    print(
        f"skin {f} r_max: M/s {[round(x[0], 2) for x in v]} builds {v[0][1]} "
        f"pairs/particle {v[0][2]:.2f}"
    )
