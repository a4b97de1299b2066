"""Compile the GPU engine's kernels to PTX without a GPU (a check that numba-cuda accepts
them for a real device, which the CUDA simulator does not test).

Needs numba-cuda and NVVM (pip install "numba-cuda[cu12]"), no driver: numba-cuda asks
the current device for its compute capability while typing device-function calls, so
this probe (and only this probe) answers for it. Prints each kernel's PTX size and the
number of fused multiply-adds NVVM made (the reason a GPU run differs from the CPU's in
the last bits).

    python benchmarks/probes/cuda_ptx_check.py [--cc 9.0]
"""

from __future__ import annotations

import argparse
import os
import types as pytypes

os.environ["NUMBA_ENABLE_CUDASIM"] = "0"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cc", default="9.0", help="compute capability (default 9.0, H100)")
    cc = tuple(int(v) for v in ap.parse_args().cc.split("."))
    import numba.cuda.dispatcher as dispatcher

    dispatcher.get_current_device = lambda: pytypes.SimpleNamespace(compute_capability=cc)
    from numba import cuda, types

    from heapflow.dem import cuda_kernels as CK

    f8 = types.float64
    i8 = types.int64
    v2 = types.Array(f8, 2, "C")
    v1 = types.Array(f8, 1, "C")
    P = types.Tuple([v2] * 5 + [v1] * 3 + [types.Array(types.boolean, 1, "C")])
    ia = types.Array(i8, 1, "C")
    L = types.Tuple([ia, ia, ia, ia, v2, v2, types.Array(types.uint8, 1, "C"), ia, v2, v1])
    W = types.Tuple([types.Array(f8, 3, "C"), ia, v2, v2, v2, v2, v2, v1,
                     types.Array(types.uint8, 1, "C")])  # fmt: skip
    C = types.UniTuple(f8, 7)
    g = types.UniTuple(f8, 3)
    flags = types.Array(types.int32, 1, "C")
    sigs = {
        "kick_drift": (i8, i8, f8, f8, P, L, flags),
        "move_walls": (i8, i8, f8, W, flags),
        "pair_forces": (i8, i8, f8, P, L, C, flags),
        "gather_kick": (i8, i8, i8, f8, g, P, L, W, C, flags),
        "gather_kick_drift": (i8, i8, i8, f8, g, f8, P, L, W, C, flags),
    }
    from heapflow.dem import cuda_lists as CL

    b1 = types.Array(types.boolean, 1, "C")
    G = types.UniTuple(ia, 3)
    i3 = types.UniTuple(i8, 3)
    list_sigs = {
        "bounds": (i8, v2, v1),
        "bin_cells": (i8, v2, types.UniTuple(f8, 3), f8, i3, ia, ia),
        "fill_cells": (i8, ia, ia, ia, ia),
        "sort_cells": (i8, ia, ia),
        "count_pairs": (i8, v2, v1, ia, b1, G, i3, f8, ia),
        "fill_pairs": (i8, v2, v1, ia, b1, G, i3, f8, ia, G),
        "count_reverse": (i8, ia, ia),
        "fill_reverse": (i8, ia, ia, ia, ia),
        "contact_slots": (i8, ia, ia, ia, ia, ia, G),
        "carry_history": (i8, ia, ia, v2, ia, ia, ia, v2),
        "gather_rows_2d": (i8, ia, v2, v2),
        "gather_rows_3d": (i8, ia, types.Array(f8, 3, "C"), types.Array(f8, 3, "C")),
        "_scan_write": (i8, ia, ia, ia),
        "in_box": (i8, v2, types.UniTuple(f8, 3), types.UniTuple(f8, 3), ia),
        "compact": (i8, ia, ia, ia),
        "zero_dynamics": (i8, ia, P),
    }
    kernels = [(CK, k, v) for k, v in sigs.items()] + [(CL, k, v) for k, v in list_sigs.items()]
    for mod, name, sig in kernels:
        ptx, _ = cuda.compile_ptx(getattr(mod, name).py_func, sig, cc=cc)
        fma = sum("fma.rn.f64" in line for line in ptx.splitlines())
        print(f"{name:12s} PTX {len(ptx):7d} chars, {fma:3d} fma.rn.f64 (sm_{cc[0]}{cc[1]})")


if __name__ == "__main__":
    main()
