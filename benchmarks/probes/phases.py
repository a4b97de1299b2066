"""Per-kernel timing of one engine on the bench scene (both designs)."""

import sys
import time

import numpy as np

from heapflow import bench
from heapflow.dem import kernels as K
from heapflow.dem import set_threads

threads = int(sys.argv[1]) if len(sys.argv) > 1 else 1
set_threads(threads)
sc = bench.make_scene(20000)
sim = bench._our_sim(sc)
sim.run(60)
st = sim.state
P = sim._particles()
L = sim._pair_list()
C = sim._contact_params()
nw, wp, wn, wv, wlo, whi, wmu = sim._wall_arrays()
W = K.WallSet(
    int(nw), sim._whist, sim._wmask, wp, wn, wv, wlo, whi, wmu, np.zeros(max(nw, 1), np.uint8)
)
dt = sim.dt
g = sim.gravity


def t(f, *a, rep=20):
    f(*a)
    best = 1e9
    for _ in range(6):
        t0 = time.perf_counter()
        for _ in range(rep):
            f(*a)
        best = min(best, (time.perf_counter() - t0) / rep / st.n * 1e9)
    return best


out = {}
if hasattr(K, "forces"):
    out["forces"] = t(K.forces, dt, g[0], g[1], g[2], P, L, W, C)
    out["kick_kick_drift"] = t(K.kick_kick_drift, dt, P, L)
    print("entries/particle", sim._nentries / st.n)
else:
    out["pair_forces"] = t(K.pair_forces, dt, P, L, C)
    out["gather_kick_drift"] = t(K.gather_kick_drift, dt, g[0], g[1], g[2], P, L, W, C, True)
    print("pairs/particle", sim.npairs / st.n)
a, b, d, h = sim._touching_pairs()
print("touching pairs/particle", len(a) / st.n, "builds", sim.n_builds)
t0 = time.perf_counter()
sim.rebuild()
print("rebuild ns/particle", (time.perf_counter() - t0) / st.n * 1e9)
print({k: round(v, 1) for k, v in out.items()}, "ns per particle per call")
