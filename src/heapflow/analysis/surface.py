"""Surface height h(x, t), local slope dh/dx, mean slope, flux q(x, t), deviations.

Small pure functions on arrays; the last axis is x (or z for column profiles), leading axes
(time, runs) broadcast. All lengths in m, times in s, fluxes in m^2/s, angles in degrees.

Surface height (the definition used throughout heapflow): in each column of bins, scanning
down from the top, h is the first height where the gap-averaged packing fraction reaches
half its bulk value, ``phi_bulk / 2``, interpolated linearly between the centres of the two
bins that bracket the crossing. ``phi_bulk`` is measured (:func:`bulk_packing_fraction`):
the median packing fraction of the bins that are clearly inside the packing.
"""

from __future__ import annotations

import numpy as np


def bulk_packing_fraction(packing_fraction, floor: float = 0.4) -> float:
    """phi_bulk: median gap-averaged packing fraction of the bins with phi > ``floor``
    (the bins inside the packing, away from the surface); NaN if there are none."""
    phi = np.asarray(packing_fraction, dtype=float)
    inside = phi[np.isfinite(phi) & (phi > floor)]
    return float(np.median(inside)) if inside.size else float("nan")


def surface_height(packing_fraction, z, phi_bulk: float, fraction: float = 0.5):
    """h: height (m) where phi first reaches ``fraction * phi_bulk`` scanning down each
    column, linearly interpolated between bin centres.

    ``packing_fraction (..., nz)`` on bin centres ``z (nz)`` (increasing). Returns an array
    of shape ``(...)``; NaN for a column that never reaches the threshold. A column full
    to the top bin gives the top bin centre.
    """
    phi = np.asarray(packing_fraction, dtype=float)
    z = np.asarray(z, dtype=float)
    thr = fraction * phi_bulk
    above = np.nan_to_num(phi, nan=0.0) >= thr
    nz = z.size
    # index of the topmost bin at or above the threshold
    rev = above[..., ::-1]
    has = rev.any(axis=-1)
    top = nz - 1 - np.argmax(rev, axis=-1)
    top = np.where(has, top, 0)
    nxt = np.minimum(top + 1, nz - 1)
    p0 = np.take_along_axis(phi, top[..., None], axis=-1)[..., 0]
    p1 = np.take_along_axis(phi, nxt[..., None], axis=-1)[..., 0]
    p1 = np.nan_to_num(p1, nan=0.0)
    dz = z[nxt] - z[top]
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = np.where(p0 > p1, (p0 - thr) / (p0 - p1), 0.0)
    h = z[top] + np.clip(frac, 0.0, 1.0) * dz
    return np.where(has, h, np.nan)


def local_slope(h, x, window: float = 0.05, min_points: int = 3):
    """dh/dx at every x: slope of the least-squares line through the points of ``h``
    with ``|x_j - x_i| <= window / 2`` (the paper's 5 cm interval). ``h (..., nx)``,
    ``x (nx)`` increasing (m). Windows are cut at the ends of the data; NaNs are skipped;
    fewer than ``min_points`` points give NaN. Dimensionless (dh/dx = -tan alpha)."""
    h = np.asarray(h, dtype=float)
    x = np.asarray(x, dtype=float)
    half = 0.5 * window + 1e-9 * max(1.0, abs(window))
    lo = np.searchsorted(x, x - half, side="left")
    hi = np.searchsorted(x, x + half, side="right")
    ok = np.isfinite(h)
    xs = x - x.mean()  # centred for conditioning
    w = ok.astype(float)
    hv = np.where(ok, h, 0.0)

    def csum(a):
        c = np.cumsum(a, axis=-1)
        return np.concatenate([np.zeros(c.shape[:-1] + (1,)), c], axis=-1)

    S = [csum(w), csum(w * xs), csum(w * xs * xs), csum(hv), csum(hv * xs)]
    n, sx, sxx, sh, sxh = (s[..., hi] - s[..., lo] for s in S)
    with np.errstate(invalid="ignore", divide="ignore"):
        den = n * sxx - sx * sx
        slope = (n * sxh - sx * sh) / den
    return np.where((n >= min_points) & (den > 0), slope, np.nan)


def mean_slope(h, x, x_min: float | None = None, x_max: float | None = None):
    """Mean surface angle alpha_bar (degrees): ``-atan`` of the slope of the least-squares
    line through h over ``x_min <= x <= x_max``. ``h (..., nx)``; returns ``(...)``."""
    h = np.asarray(h, dtype=float)
    x = np.asarray(x, dtype=float)
    sel = np.ones(x.size, bool)
    if x_min is not None:
        sel &= x >= x_min
    if x_max is not None:
        sel &= x <= x_max
    xs, hs = x[sel], h[..., sel]
    ok = np.isfinite(hs)
    w = ok.astype(float)
    hv = np.where(ok, hs, 0.0)
    n = w.sum(-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        xm = (w * xs).sum(-1) / n
        hm = hv.sum(-1) / n
        dx = xs - xm[..., None]
        b = (w * dx * (hv - hm[..., None])).sum(-1) / (w * dx * dx).sum(-1)
    return np.where(n >= 2, -np.degrees(np.arctan(b)), np.nan)


def flux(velocity_x, packing_fraction, z, phi_bar: float):
    """q(x, t) = (1 / phi_bar) * integral of u phi dz (m^2/s), a midpoint sum over the z
    bins (centres ``z``, equally spaced). Empty bins (NaN velocity) contribute nothing."""
    u = np.nan_to_num(np.asarray(velocity_x, dtype=float), nan=0.0)
    phi = np.nan_to_num(np.asarray(packing_fraction, dtype=float), nan=0.0)
    z = np.asarray(z, dtype=float)
    dz = float(z[1] - z[0]) if z.size > 1 else 1.0
    return (u * phi).sum(axis=-1) * dz / phi_bar


def heap_packing_fraction(packing_fraction, z, h, dz: float | None = None,
                          floor: float = 0.0, x=None, x_min: float | None = None) -> float:
    """Measured phi_bar: mean gap-averaged packing fraction over all bins lying wholly
    below the surface (``packing_fraction (..., nx, nz)``, ``h (..., nx)``), leaving out
    the bins within ``floor`` (m) of the bottom wall (the wall-ordered first layers) and,
    given bin centres ``x``, the columns with x < ``x_min`` (the feed zone)."""
    phi = np.asarray(packing_fraction, dtype=float)
    z = np.asarray(z, dtype=float)
    if dz is None:
        dz = float(z[1] - z[0]) if z.size > 1 else 0.0
    below = (z + 0.5 * dz) <= np.asarray(h, dtype=float)[..., None]
    below &= np.isfinite(phi) & ((z - 0.5 * dz) >= floor - 1e-12)
    if x is not None and x_min is not None:
        below &= (np.asarray(x, dtype=float) >= x_min)[:, None]
    return float(phi[below].mean()) if below.any() else float("nan")


def interp_in_time(t, values, t0: float):
    """``values (nt, ...)`` linearly interpolated to time ``t0`` (clamped to the ends)."""
    t = np.asarray(t, dtype=float)
    values = np.asarray(values, dtype=float)
    if t0 <= t[0]:
        return values[0]
    if t0 >= t[-1]:
        return values[-1]
    j = int(np.searchsorted(t, t0))
    a = (t0 - t[j - 1]) / (t[j] - t[j - 1])
    return (1 - a) * values[j - 1] + a * values[j]


#: The reference state h(x, 0): the surfaces of the last REFERENCE_WINDOW s before the
#: change, at least REFERENCE_MIN_FRAMES of them.
REFERENCE_WINDOW = 0.5
REFERENCE_MIN_FRAMES = 3


def reference_frames(t, t_ref: float = 0.0, window: float = REFERENCE_WINDOW,
                     min_frames: int = REFERENCE_MIN_FRAMES) -> np.ndarray:
    """Indices of the frames of the reference state: those with
    ``t_ref - window <= t <= t_ref``, widened to the last ``min_frames`` frames at or
    before ``t_ref`` when the window holds fewer; never a frame after ``t_ref``. Empty when
    no frame precedes ``t_ref``."""
    t = np.asarray(t, dtype=float)
    before = np.flatnonzero(t <= t_ref + 1e-12)
    inside = before[t[before] >= t_ref - window - 1e-12]
    if inside.size >= min_frames:
        return inside
    return before[-min_frames:] if before.size else before


def reference_surface(h, t, q1: float, width: float, t_ref: float = 0.0,
                      window: float = REFERENCE_WINDOW,
                      min_frames: int = REFERENCE_MIN_FRAMES):
    """h(x, t_ref), the reference state: the mean over the frames of
    :func:`reference_frames` of h(x, t_i) + v_r1 (t_ref - t_i), v_r1 = q1 / W (each
    surface carried forward along the q1 steady rise, so that h~ averages to zero over
    the window). Returns ``(h0 (nx), frames)``; raises HeapflowError when no frame lies at
    or before ``t_ref`` (there is no state before the change to compare with)."""
    from ..errors import HeapflowError

    h = np.asarray(h, dtype=float)
    t = np.asarray(t, dtype=float)
    idx = reference_frames(t, t_ref, window, min_frames)
    if idx.size == 0:
        raise HeapflowError(
            f"reference state: no frame at or before the change (t = {t_ref:g} s; the record "
            f"starts at t = {t[0]:.4g} s), so h~ = h - h(x, 0) - v_r1 t cannot be formed")
    shifted = h[idx] + (q1 / width) * (t_ref - t[idx])[:, None]
    with np.errstate(invalid="ignore"):
        cnt = np.isfinite(shifted).sum(axis=0)
        h0 = np.where(cnt > 0, np.nansum(shifted, axis=0) / np.maximum(cnt, 1), np.nan)
    return h0, idx


def surface_deviation(h, t, q1: float, width: float, t_ref: float = 0.0, h0=None):
    """h~(x, t) = h(x, t) - h(x, 0) - v_r1 t (m), v_r1 = q1 / W; h(x, 0) is h interpolated
    to ``t_ref`` (the feed change, t = 0), or, given ``h0``, that reference state (see
    :func:`reference_surface`: the measurement's choice)."""
    h = np.asarray(h, dtype=float)
    t = np.asarray(t, dtype=float)
    h0 = interp_in_time(t, h, t_ref) if h0 is None else np.asarray(h0, dtype=float)
    return h - h0[None, :] - (q1 / width) * (t - t_ref)[:, None]


def flux_deviation(q, x, q1: float, width: float):
    """q~(x, t) = q - q1 (1 - x / W) (m^2/s)."""
    return np.asarray(q, dtype=float) - q1 * (1.0 - np.asarray(x, dtype=float) / width)
