"""Probe used for BENCHMARKS.md ("Kernel designs tried for issue 13"); run from the repo root."""
import time

import numpy as np
from numba import njit

from heapflow.dem.contact import contact_step


@njit(cache=False)
def run(n_, delta, dprev, v, u, h, kn, dt, out):
    for i in range(n_.shape[0]):
        r = contact_step(
            (n_[i, 0], n_[i, 1], n_[i, 2]),
            delta[i],
            dprev[i],
            (v[i, 0], v[i, 1], v[i, 2]),
            (u[i, 0], u[i, 1], u[i, 2]),
            (h[i, 0], h[i, 1], h[i, 2]),
            (kn, 0.001, 0.3 * kn, 0.0, 0.4),
            dt,
        )
        for c in range(7):
            out[i, c] = r[c]


rng = np.random.default_rng(0)
m = 20000
n_ = rng.normal(size=(m, 3))
n_ /= np.linalg.norm(n_, axis=1)[:, None]
delta = rng.uniform(1e-7, 1e-5, m)
dprev = delta * rng.uniform(0.9, 1.1, m)
v = rng.normal(0, 0.01, (m, 3))
u = v.copy()
h = rng.normal(0, 1e-6, (m, 3))
out = np.zeros((m, 7))
for _frac_slide in (0.0,):
    run(n_, delta, dprev, v, u, h, 100.0, 2.5e-6, out)
    best = 1e9
    for _ in range(10):
        t0 = time.perf_counter()
        run(n_, delta, dprev, v, u, h, 100.0, 2.5e-6, out)
        best = min(best, time.perf_counter() - t0)
    print("ns per contact_step", best / m * 1e9)
