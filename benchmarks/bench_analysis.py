"""Binning throughput: heapflow's volumetric binning (numba) against plain peers.

Peers, measured in the same run on the same particles and grid (10 mm x 2 mm bins):

* ``scipy.stats.binned_statistic_2d``: centre-point binning (each particle's whole volume
  goes to the bin holding its centre), the usual quick method;
* ``numpy.histogram2d`` with weights: the same centre-point binning;
* :func:`heapflow.analysis.binning.bin_volume_numpy`: our volumetric method in plain numpy.

Run:  flock /tmp/heapflow-bench.lock python benchmarks/bench_analysis.py [--n 200000]
Prints particles per second (median of repeats) for each method.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy import stats

from heapflow.analysis.binning import bin_edges, bin_volume, bin_volume_numpy


def heap_particles(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    x = rng.uniform(0, 0.69, n)
    z = rng.uniform(0, 1, n) * (0.05 + 0.4 * (1 - x / 0.69))
    pos = np.column_stack([x, rng.uniform(0.001, 0.011, n), z])
    return pos, rng.uniform(0.9e-3, 1.1e-3, n), rng.normal(0, 0.1, n)


def timeit(fn, repeat: int) -> float:
    fn()  # warm-up (numba compile / caches)
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=200_000, help="particles per frame")
    ap.add_argument("--repeat", type=int, default=5)
    a = ap.parse_args(argv)
    pos, rad, u = heap_particles(a.n)
    xe, ze = bin_edges(0, 0.69, 0.010), bin_edges(0, 0.46, 0.002)
    vp = 4 / 3 * np.pi * rad**3

    def ours():
        return bin_volume(pos, rad, u, xe, ze)

    def ours_numpy():
        return bin_volume_numpy(pos, rad, u, xe, ze)

    def scipy_peer():
        v = stats.binned_statistic_2d(pos[:, 0], pos[:, 2], vp, "sum", bins=[xe, ze])
        m = stats.binned_statistic_2d(pos[:, 0], pos[:, 2], vp * u, "sum", bins=[xe, ze])
        return v.statistic, m.statistic

    def numpy_peer():
        v, _, _ = np.histogram2d(pos[:, 0], pos[:, 2], bins=[xe, ze], weights=vp)
        m, _, _ = np.histogram2d(pos[:, 0], pos[:, 2], bins=[xe, ze], weights=vp * u)
        return v, m

    # sanity check: the two volumetric versions agree exactly; the centre-point peers hold
    # a little more volume (they keep the parts of spheres that stick out of the grid)
    vols = [f()[0].sum() for f in (ours, ours_numpy, scipy_peer, numpy_peer)]
    assert np.isclose(vols[0], vols[1], rtol=1e-12) and np.isclose(vols[2], vols[3])
    assert np.isclose(vols[0], vols[2], rtol=1e-2), vols
    print(f"particles per frame: {a.n}, grid {xe.size - 1} x {ze.size - 1} bins")
    rows = [("heapflow bin_volume (numba, volumetric)", ours),
            ("heapflow bin_volume_numpy (numpy, volumetric)", ours_numpy),
            ("scipy.stats.binned_statistic_2d (centre point)", scipy_peer),
            ("numpy.histogram2d (centre point)", numpy_peer)]
    for name, fn in rows:
        t = timeit(fn, a.repeat)
        print(f"{name:50s} {t * 1e3:9.2f} ms  {a.n / t / 1e6:7.2f} M particles/s")


if __name__ == "__main__":
    main()
