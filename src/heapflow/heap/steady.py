"""The steady-state check before a transition: the surface rises uniformly at v_r = q1/W.

For a steady feed the whole free surface of a bounded heap rises at v_r = q/W (the paper,
after Fan et al. 2013). Over the check window the rise velocity of every surface bin
downstream of the feed zone (and one bin away from the endwall) is the slope of a
least-squares line through its window-averaged heights h(x, t). The check passes when the
mean rise velocity and the mean over each of ``n_segments`` equal stretches of x all lie
within ``tolerance`` of q1/W.
"""

from __future__ import annotations

import numpy as np


def rise_velocity(t, h):
    """Least-squares slope dh/dt (m/s) of each column of ``h`` (nt, nx) against ``t`` (s);
    NaN where fewer than three finite samples."""
    t = np.asarray(t, float)
    h = np.asarray(h, float)
    out = np.full(h.shape[1], np.nan)
    for j in range(h.shape[1]):
        ok = np.isfinite(h[:, j])
        if ok.sum() >= 3:
            out[j] = np.polyfit(t[ok], h[ok, j], 1)[0]
    return out


def check_steady_state(t, x_surface, h, q1, width, feed_zone_width, tolerance=0.1,
                       n_segments=3, bin_width=None) -> dict:
    """The steady-state record: ``ok``, ``v_expected`` = q1/W, ``v_mean``, ``v_segments``
    (m/s), ``relative_error`` of the mean, ``max_segment_error``, ``x_range`` (m), and the
    per-bin ``v_bins``/``x_bins``."""
    x = np.asarray(x_surface, float)
    dxs = bin_width if bin_width is not None else (x[1] - x[0] if x.size > 1 else width)
    sel = (x > feed_zone_width) & (x < width - dxs)
    v = rise_velocity(t, np.asarray(h)[:, sel])
    xs = x[sel]
    v_exp = q1 / width
    ok_bins = np.isfinite(v)
    if not ok_bins.any() or v_exp <= 0:
        return {"ok": False, "v_expected": v_exp, "v_mean": float("nan"), "v_segments": [],
                "relative_error": float("nan"), "max_segment_error": float("nan"),
                "x_range": [float(feed_zone_width), float(width)], "v_bins": v.tolist(),
                "x_bins": xs.tolist(), "reason": "no surface measured in the check window"}
    v_mean = float(np.nanmean(v))
    segs = [s for s in np.array_split(np.arange(xs.size), n_segments) if s.size]
    v_seg = [float(np.nanmean(v[s])) if np.isfinite(v[s]).any() else float("nan")
             for s in segs]
    err = abs(v_mean - v_exp) / v_exp
    seg_err = max(abs(vs - v_exp) / v_exp for vs in v_seg)
    ok = bool(err <= tolerance and seg_err <= tolerance)
    return {"ok": ok, "v_expected": float(v_exp), "v_mean": v_mean, "v_segments": v_seg,
            "relative_error": float(err), "max_segment_error": float(seg_err),
            "x_range": [float(xs.min()), float(xs.max())], "v_bins": v.tolist(),
            "x_bins": xs.tolist(), "reason": "" if ok else "rise velocity not uniform or "
            "not q1/W within the tolerance"}


def steady_state_from_store(store_path, q1: float, width: float, feed_zone_width: float,
                            window: float, tolerance: float = 0.1,
                            bin_width: float | None = None) -> tuple[dict, dict, str]:
    """Run :func:`check_steady_state` on the sampled surface of a run file (``/fields`` of
    run.h5) over the last ``window`` seconds before t = 0.

    Returns ``(record, attrs, message)``: the record, the same as HDF5-ready attributes
    (lists as JSON, plus ``window``) for ``/steady_state``, and a one-line log message.
    ``record`` is None when fewer than three windows precede t = 0.
    """
    import json

    import h5py

    with h5py.File(store_path, "r") as f:
        t = f["fields/t"][()]
        h = f["fields/surface_height"][()]
        xs = f["fields/x_surface"][()]
    sel = (t >= -window) & (t <= 0)
    if sel.sum() < 3:
        return None, {}, "steady-state check skipped: fewer than 3 windows before t = 0"
    res = check_steady_state(t[sel], xs, h[sel], q1, width, feed_zone_width, tolerance,
                             bin_width=bin_width)
    attrs = {k: (json.dumps(v) if isinstance(v, list) else v) for k, v in res.items()}
    attrs["window"] = window
    msg = (f"steady-state check over the last {window} s: rise velocity "
           f"{res['v_mean'] * 1e3:.3g} mm/s (q1/W = {res['v_expected'] * 1e3:.3g} mm/s, "
           f"error {res['relative_error']:.1%}, worst segment "
           f"{res['max_segment_error']:.1%}): {'ok' if res['ok'] else 'NOT steady'}")
    return res, attrs, msg
