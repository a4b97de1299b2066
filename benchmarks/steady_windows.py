"""Steady-state check (10 % per third) over windows ending at several times into q1.

Used by BENCHMARKS.md ("Fast steady preparation"):
    python benchmarks/steady_windows.py RUN/run.h5 Q1_STAGE_SECONDS
"""
import sys

import h5py
import numpy as np

from heapflow.heap.steady import check_steady_state

path = sys.argv[1]
dur = float(sys.argv[2])  # q1 stage length (s)
with h5py.File(path) as f:
    t = f["fields/t"][:]
    h = f["fields/surface_height"][:].astype(float)
    xs = f["fields/x_surface"][:]
    q1, w, fz = (float(f.attrs[k]) for k in ("q1", "width", "feed_zone_width"))
print(f"frames {t.min():.3f}..{t.max():.3f} s, q1/W = {q1 / w * 1e3:.3f} mm/s")
for win in (1.0, 2.0):
    for end in np.arange(-dur + win, 0.001, 0.25):
        sel = (t > end - win) & (t <= end + 1e-9)
        if sel.sum() < 3:
            continue
        r = check_steady_state(t[sel], xs, h[sel], q1, w, fz)
        segs = ", ".join(f"{100 * (v / r['v_expected'] - 1):+.0f}" for v in r["v_segments"])
        print(f"window {win:.1f} s ending {end + dur:4.2f} s into q1: "
              f"{'PASS' if r['ok'] else 'fail'}  mean {100 * r['relative_error']:.1f} %, "
              f"thirds {segs} %")
