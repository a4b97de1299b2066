"""The surface angle of a heap run per sampled window, straight from its run.h5 (also while
the run is going: the file is read without HDF5 locking).

Per window: the angle of the least-squares line through the sampled surface h(x) over
0.1 m < x < W - 4 cm (clear of the impact zone and of the endwall), and h at x = 0.1 m and
at x = W - 3 cm. Used for the paper case's preparation (BENCHMARKS.md, "The paper case").

    python benchmarks/surface_angle.py RUN/run.h5 [EVERY]      # every EVERY-th window
"""

import sys

import h5py
import numpy as np


def main(path: str, every: int = 1) -> None:
    with h5py.File(path, "r", locking=False) as f:
        g = f["fields"]
        t, h, xs = g["t"][()], g["surface_height"][()], g["x_surface"][()]
        width = float(f.attrs["width"])
    sel = (xs > 0.1) & (xs < width - 0.04)
    for i in range(0, len(t), every):
        slope = np.polyfit(xs[sel], h[i][sel], 1)[0]
        print(f"{t[i]:7.3f} s  angle {np.degrees(np.arctan(-slope)):.2f} deg  "
              f"h(0.1 m) = {np.interp(0.1, xs, h[i]) * 100:.2f} cm  "
              f"h(W - 3 cm) = {np.interp(width - 0.03, xs, h[i]) * 100:.2f} cm")


if __name__ == "__main__":
    main(sys.argv[1], *(int(a) for a in sys.argv[2:3]))
