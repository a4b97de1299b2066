"""Does this machine's memory bandwidth scale from 1 to 2 threads? (issue 13 probe)

A triad a = b + s c (STREAM's kernel) over arrays of a given total size, and a
compute-bound loop (a long chain of sqrt per element) as the control, each run with 1 and
2 numba threads. Prints GB/s (triad: 24 bytes per element) or Melem/s and the 2/1 ratio.

    python benchmarks/probes/bandwidth_scaling.py [--reps 20]
"""

import argparse
import time

import numba
import numpy as np
from numba import njit, prange


@njit(parallel=True, cache=True)
def triad(a, b, c, s):
    for i in prange(a.size):
        a[i] = b[i] + s * c[i]


@njit(parallel=True, cache=True)
def compute(a, b):
    for i in prange(a.size):
        x = b[i]
        for _ in range(64):
            x = np.sqrt(x + 1.0)
        a[i] = x


def best_time(fn, args, reps):
    fn(*args)
    best = np.inf
    for _ in range(reps):
        t0 = time.perf_counter()
        fn(*args)
        best = min(best, time.perf_counter() - t0)
    return best


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--reps", type=int, default=20)
    args = ap.parse_args()
    print("| loop | working set | 1 thread | 2 threads | 2/1 |")
    print("| --- | --- | --- | --- | --- |")
    for mb in (2, 24, 96, 384):
        n = mb * 2**20 // 24
        a, b, c = np.zeros(n), np.random.rand(n), np.random.rand(n)
        rates = []
        for t in (1, 2):
            numba.set_num_threads(t)
            dt = best_time(triad, (a, b, c, 1.5), args.reps)
            rates.append(24 * n / dt / 1e9)
        print(f"| triad | {mb} MiB | {rates[0]:.1f} GB/s | {rates[1]:.1f} GB/s "
              f"| {rates[1] / rates[0]:.2f} |")
    n = 2**20
    a, b = np.zeros(n), np.random.rand(n)
    rates = []
    for t in (1, 2):
        numba.set_num_threads(t)
        dt = best_time(compute, (a, b), max(3, args.reps // 4))
        rates.append(n / dt / 1e6)
    print(f"| 64 sqrt per element | 16 MiB | {rates[0]:.1f} M/s | {rates[1]:.1f} M/s "
          f"| {rates[1] / rates[0]:.2f} |")


if __name__ == "__main__":
    main()
