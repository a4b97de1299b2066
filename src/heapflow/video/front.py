"""Surface-only quantities of a transition from ``surface_height (t, x)``: the surface
deviation h~, the wedge front x_f(t) and the propagation constant C of Eq. 2.

The front follows the paper's definition: scanning downstream from the feed zone, x_f is
where |h~| first falls below d/2, with h~ = h(x, t) - h(x, 0) - v_r1 t and v_r1 = q1 / W.
When :mod:`heapflow.analysis.front` is available its ``front_position`` is used, so that
video and particle fronts are found by the same code; otherwise a local implementation
with the same conventions (NaN before a wedge exists, W once the front reached the endwall).
"""

from __future__ import annotations

import numpy as np

from ..errors import HeapflowError


def surface_deviation(h, t, v_r1: float):
    """h~ (m) = h(x, t) - h(x, 0) - v_r1 t for ``h (nt, nx)`` on times ``t (nt)`` (s);
    h(x, 0) is the row at t = 0 (which must be present). ``v_r1`` in m/s."""
    h = np.asarray(h, dtype=float)
    t = np.asarray(t, dtype=float)
    i0 = int(np.argmin(np.abs(t)))
    if t.size == 0 or abs(t[i0]) > 1e-6 * max(1.0, float(np.ptp(t))):
        raise HeapflowError("surface deviation: the fields have no sample at t = 0")
    return h - h[i0][None, :] - v_r1 * t[:, None]


def _front_position_local(h_dev, x, threshold: float, width: float, x_start: float = 0.0):
    a = np.abs(np.asarray(h_dev, dtype=float))
    x = np.asarray(x, dtype=float)
    j0 = int(np.searchsorted(x, x_start - 1e-12))
    xs, a = x[j0:], a[:, j0:]
    out = np.full(a.shape[0], np.nan)
    if xs.size == 0:
        return out
    below = a < threshold
    anyb = below.any(axis=1)
    first = np.argmax(below, axis=1)
    out[~anyb] = width
    ok = anyb & (first > 0)
    i = first[ok]
    hi, lo = a[ok, i - 1], a[ok, i]
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = np.where(np.isfinite(hi) & (hi > lo), (hi - threshold) / (hi - lo), 1.0)
    out[ok] = xs[i - 1] + np.clip(frac, 0.0, 1.0) * (xs[i] - xs[i - 1])
    return out


def front_position(h_dev, x, threshold: float, width: float, x_start: float = 0.0):
    """x_f(t) (m): where |h~| first falls below ``threshold`` (= d/2, m) scanning
    downstream from ``x_start``; NaN while there is no wedge, ``width`` (W) once the front
    has reached the endwall."""
    try:
        from ..analysis.front import front_position as analysis_front
    except ImportError:  # the analysis layer is optional for video work
        analysis_front = _front_position_local
    return analysis_front(h_dev, x, threshold, width, x_start=x_start)


def fit_propagation_constant(t, x_front, width: float, t_min: float = 0.0):
    """Fit Eq. 2, x_f = sqrt(C t), to the fronts with t > ``t_min`` that have not reached
    the endwall. Returns ``(C, C_stderr, n_points)``, C in m^2/s."""
    from scipy.optimize import curve_fit

    t = np.asarray(t, dtype=float)
    xf = np.asarray(x_front, dtype=float)
    ok = (t > t_min) & np.isfinite(xf) & (xf > 0) & (xf < width)
    if np.count_nonzero(ok) < 3:
        raise HeapflowError(
            f"front fit: only {np.count_nonzero(ok)} front positions between the feed zone "
            "and the endwall (need 3)"
        )
    c0 = float(np.mean(xf[ok] ** 2 / t[ok]))
    popt, pcov = curve_fit(lambda tt, c: np.sqrt(np.abs(c) * tt), t[ok], xf[ok], p0=[c0])
    return float(abs(popt[0])), float(np.sqrt(pcov[0, 0])), int(np.count_nonzero(ok))
