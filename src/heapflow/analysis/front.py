"""The wedge front x_f(t) (paper, Figs. 1b and 2b).

The paper defines the front as the location where the surface deviation h~ becomes larger
than d/2. Scanning downstream from the feed zone, the front is where |h~| first falls below
``threshold = d/2``; the position is interpolated linearly between the last bin above and
the first bin below the threshold (exact for a straight wedge). |h~| makes the same
definition serve slow-to-fast (h~ > 0) and fast-to-slow (h~ < 0) transitions.

Conventions: x_f is NaN while the first scanned bin is already below the threshold (no
wedge yet, e.g. t <= 0), and W when no bin is below it (the front has reached the
endwall).
"""

from __future__ import annotations

import numpy as np


def front_position(h_dev, x, threshold: float, width: float, x_start: float = 0.0):
    """x_f(t) (m) from ``h_dev (nt, nx)`` = h~ on bin centres ``x (nx)``.

    ``threshold`` is d/2 (m); scanning starts at the first bin with ``x >= x_start``.
    Returns an array of shape ``(nt,)``.
    """
    hd = np.abs(np.asarray(h_dev, dtype=float))
    x = np.asarray(x, dtype=float)
    if hd.ndim == 1:
        hd = hd[None, :]
    j0 = int(np.searchsorted(x, x_start - 1e-12))
    xs = x[j0:]
    a = hd[:, j0:]
    below = a < threshold  # NaN compares False: a missing bin does not end the wedge
    out = np.full(a.shape[0], np.nan)
    if xs.size == 0:
        return out
    anyb = below.any(axis=1)
    first = np.argmax(below, axis=1)
    out[~anyb] = width
    ok = anyb & (first > 0)
    i = first[ok]
    hi, lo = a[ok, i - 1], a[ok, i]
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = np.where(np.isfinite(hi) & (hi > lo), (hi - threshold) / (hi - lo), 1.0)
    out[ok] = xs[i - 1] + np.clip(frac, 0, 1) * (xs[i] - xs[i - 1])
    return out


def wall_arrival_time(t, x_front, width: float, tol: float = 0.0):
    """t_w: first time (s) at which x_f >= W - tol, or NaN if the front never gets there."""
    t = np.asarray(t, dtype=float)
    xf = np.asarray(x_front, dtype=float)
    hit = np.flatnonzero(np.nan_to_num(xf, nan=-np.inf) >= width - tol)
    return float(t[hit[0]]) if hit.size else float("nan")
