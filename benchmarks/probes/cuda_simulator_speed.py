"""Steps per second of the GPU engine under numba's CUDA simulator, with the simulator's
own scheduling (one Python thread per CUDA thread, polled) and with heapflow's (each
block's threads run one after the other in the calling thread), on the same settling
column of n spheres; and the CPU engine's time on it. Both CUDA runs must give the CPU
run's positions bit for bit.

    NUMBA_ENABLE_CUDASIM=1 python benchmarks/probes/cuda_simulator_speed.py [--n 120] [--steps 300]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

os.environ.setdefault("NUMBA_ENABLE_CUDASIM", "1")
sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "tests"))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=120)
    ap.add_argument("--steps", type=int, default=300)
    a = ap.parse_args()
    from numba.cuda.simulator import kernel as sim_kernel

    from heapflow.dem import (
        Simulation,
        cuda_kernels,  # noqa: F401 - installs heapflow's scheduling
    )
    from heapflow.dem.cuda_simulation import CudaSimulation
    from test_cuda_engine import by_id, settling_column

    manager = sim_kernel.BlockManager
    ours = manager.run
    ref = settling_column(Simulation, n=a.n)
    t0 = time.perf_counter()
    ref.run(a.steps)
    print(f"cpu engine: {time.perf_counter() - t0:.2f} s")
    for label, run in (("simulator's scheduling", manager.simulator_run),
                       ("heapflow's scheduling", ours)):  # fmt: skip
        manager.run = run
        sim = settling_column(CudaSimulation, n=a.n)
        t0 = time.perf_counter()
        sim.run(a.steps)
        el = time.perf_counter() - t0
        same = np.array_equal(by_id(sim, "position"), by_id(ref, "position"))
        print(f"cuda, {label}: {el:.2f} s for {a.steps} steps of {a.n} spheres "
              f"({a.n * a.steps / el:.0f} particle-steps/s), bitwise = CPU: {same}")
    manager.run = ours


if __name__ == "__main__":
    main()
