"""A/B timing of the engine on the bench bed, the bed prepared once and kept in a file.

    python benchmarks/probes/ab_engine.py [--n 20000] [--steps 1000] [--threads 1]
    PYTHONPATH=/tmp/other/src python benchmarks/probes/ab_engine.py ...   # another tree

The first call prepares ``heapflow.bench.make_scene(n)`` (6000 untimed steps) and pickles
it to /tmp/heapflow_bed_<n>.pkl; later calls, from any tree, time the same bed. Prints one
JSON line: the tree, particle-steps/s and the kinetic energy after the run (same bits
-> same energy).
"""

import argparse
import json
import os
import pickle

import heapflow
from heapflow import bench

ap = argparse.ArgumentParser()
ap.add_argument("--n", type=int, default=20000)
ap.add_argument("--steps", type=int, default=1000)
ap.add_argument("--threads", type=int, default=1)
a = ap.parse_args()
path = f"/tmp/heapflow_bed_{a.n}.pkl"
if os.path.exists(path):
    with open(path, "rb") as fh:
        scene = pickle.load(fh)
else:
    scene = bench.make_scene(a.n)
    with open(path + ".tmp", "wb") as fh:
        pickle.dump(scene, fh)
    os.replace(path + ".tmp", path)
r = bench.run_ours(scene, a.steps, a.threads)
print(json.dumps({"tree": os.path.dirname(heapflow.__file__), "threads": a.threads,
                  "M_per_s": round(r["particle_steps_per_s"] / 1e6, 3),
                  "ke": r["kinetic_energy"], "builds": r["builds"]}))
