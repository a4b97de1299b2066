"""Fits of measured fields: the flux-slope relation, the front law, the mean slopes.

* Flux-slope relation (paper, Fig. 3a inset): q = -A dh/dx + B. The local instantaneous
  points scatter widely (correlation well below 1), and both variables carry noise, so
  ordinary least squares of q on dh/dx and of dh/dx on q bracket the answer and can
  differ by a factor of about two in A. We report both and an errors-in-variables fit
  (Deming regression, solved as orthogonal distance regression with odrpack), whose
  error-variance ratio is estimated from the frame-to-frame noise of each variable. The
  paper's inset plots tan(alpha) = -dh/dx against q.
* Front (Eq. 2): x_f = sqrt(C t) by nonlinear least squares (scipy.optimize.curve_fit),
  and the free power law x_f = k t^n by a straight line in log-log (scipy.stats.linregress)
  (paper: n = 1/2). Only 0 < x_f < W (the wedge inside the heap) is used.
* Mean slopes: alpha_1 (before the change), alpha_w (when the front reaches the endwall),
  alpha_2 (final), in degrees; C from Eq. 2 with the measured angles.

Confidence intervals are two-sided at ``confidence`` (default 95 %) from the fits'
standard errors and Student's t. Local points within one 5 cm slope window and in
consecutive frames are correlated, so these formal intervals are lower bounds on the real
uncertainty; ``fit_flux_slope(..., ci="bootstrap")`` resamples whole frames instead.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import optimize, stats

from ..errors import HeapflowError
from .base import require_increasing
from .fitrange import (  # noqa: F401  (impact_zone and the constants: public here too)
    IMPACT_ZONE_MIN_TOLERANCE,
    IMPACT_ZONE_SIGMAS,
    apply_fit_range,
    impact_zone,
    impact_zone_end,
    local_angle_profile,
    time_mask,
)
from .front import wall_arrival_time

#: The paper's values (Xiao et al., Fig. 3, DEM, q1 = 11 -> q2 = 35 cm^2/s, W = 0.69 m).
PAPER = {
    "A": 0.028, "B": -0.015, "a_1": 27.9, "a_w": 29.7, "exponent": 0.5,
    "q1": 11e-4, "q2": 35e-4,
}


def wedge_constant(q1: float, q2: float, a_1: float, a_w: float) -> float:
    """C = 2 (q2 - q1) / (tan alpha_w - tan alpha_1) (Eq. 2), m^2/s; angles in degrees."""
    den = math.tan(math.radians(a_w)) - math.tan(math.radians(a_1))
    return 2.0 * (q2 - q1) / den if den != 0 else float("nan")


PAPER["C"] = wedge_constant(PAPER["q1"], PAPER["q2"], PAPER["a_1"], PAPER["a_w"])


def transition_rates(fields) -> tuple[float, float]:
    """(q1, q2) (m^2/s) that the fields' h~ and q~ were taken against: the bulk rates
    ``q1_bulk``, ``q2_bulk`` when the analysis recorded them, else ``q1``, ``q2``."""
    a = fields.attrs
    missing = [k for k in ("q1", "q2") if k not in a and f"{k}_bulk" not in a]
    if missing:
        from ..errors import DataFileError

        src = a.get("source", "fields")
        raise DataFileError(f"{src}: missing attribute(s) {', '.join(missing)} (the feed rates "
                            "of the transition; give them to 'heapflow analyze' or 'surface' "
                            "with --q1/--q2)")
    return (float(a.get("q1_bulk", a["q1"])), float(a.get("q2_bulk", a["q2"])))


def _tq(confidence: float, dof: int) -> float:
    return float(stats.t.ppf(0.5 + confidence / 2, max(dof, 1)))


def _ci(value, stderr, confidence, dof):
    k = _tq(confidence, dof)
    return [float(value - k * stderr), float(value + k * stderr)]


def noise_variance(values) -> float:
    """Variance of the frame-to-frame noise of ``values (nt, nx)``: half the variance of
    the differences between consecutive frames, over all x (NaN-safe)."""
    v = np.asarray(values, dtype=float)
    d = np.diff(v, axis=0)
    d = d[np.isfinite(d)]
    return float(np.var(d) / 2) if d.size > 1 else float("nan")


def flux_slope_points(fields, x_min: float | str | None = "auto", x_max: float | None = None,
                      t_min: float | None = None, t_max: float | None = None,
                      include_feed_zone: bool = False):
    """The local (dh/dx, q) points used in the flux-slope fit: ``(slope, q, frame,
    (S, Q), x_range)``, 1-D arrays of the finite points and their frame index, the
    selected (t, x) blocks S, Q, and the [first, last] bin centre used (m). Unless
    ``include_feed_zone``, the feed zone is left out together with the bins whose slope
    window (``slope_window``, 5 cm) reaches into it:
    only x - slope_window / 2 >= feed_zone_width is used, so that no slope is fitted to the
    surface under the falling stream. ``x_min``: "auto" (default) also leaves out the
    stream's impact zone, x < :func:`impact_zone_end` (unless ``include_feed_zone``), or,
    when the fields carry an angle-fit range (``fit_x_min``, ``fit_x_max``: the analysis's
    impact zone, or a ``--fit-range`` given, which also lifts the slope-window rule), that
    range; a number (m) or None sets or drops that bound."""
    x = fields["x"].values
    t = fields["t"].values
    a = fields.attrs
    given = str(a.get("fit_range_source", "")).startswith("given")
    if x_max is None and given and x_min == "auto":
        x_max = float(a["fit_x_max"])
    sel_x = np.ones(x.size, bool)
    if include_feed_zone:
        pass
    elif given:
        sel_x &= x > float(a.get("feed_zone_width", 0.0))
    else:
        x0 = float(fields.attrs.get("feed_zone_width", 0.0))
        half = 0.5 * float(fields.attrs.get("slope_window", 0.0)) if x0 > 0 else 0.0
        strict = (x > x0) & (x - half >= x0 - 1e-9)
        # a heap hardly wider than the slope window: only the feed zone itself is left out
        sel_x &= strict if np.count_nonzero(sel_x & strict) >= 2 else (x > x0)
    if isinstance(x_min, str):
        if x_min != "auto":
            raise HeapflowError(f"x_min: a length in m, None or 'auto', got {x_min!r}")
        if include_feed_zone:
            x_min = None
        elif "fit_x_min" in a and t_min is None and t_max is None:
            x_min = float(a["fit_x_min"])
        else:
            x_min = impact_zone_end(fields, t_min, t_max)
        if x_min is not None and np.count_nonzero(sel_x & (x >= x_min - 1e-9)) < 2:
            x_min = None
    if x_min is not None:
        sel_x &= x >= x_min - 1e-9
    if x_max is not None:
        sel_x &= x <= x_max
    sel_t = time_mask(t, t_min, t_max)
    s = fields["slope"].values[np.ix_(sel_t, sel_x)]
    q = fields["flux"].values[np.ix_(sel_t, sel_x)]
    frame = np.broadcast_to(np.flatnonzero(sel_t)[:, None], s.shape)
    ok = np.isfinite(s) & np.isfinite(q)
    xs = x[sel_x]
    x_range = [float(xs.min()), float(xs.max())] if xs.size else [float("nan")] * 2
    return s[ok], q[ok], frame[ok], (s, q), x_range


def _line_from_slope_on_q(res, n):
    """Invert s = c0 + c1 q into q = -A s + B with delta-method errors."""
    c1, c0 = res.slope, res.intercept
    A = 1.0 / c1  # q = (s - c0)/c1 = -A s + B  ->  -A = 1/c1
    A = -A
    B = -c0 / c1
    # covariance of (c0, c1) from linregress
    se1, se0 = res.stderr, res.intercept_stderr
    sA = se1 / c1**2
    sB = math.hypot(se0 / c1, c0 * se1 / c1**2)
    return A, sA, B, sB


def _deming(s, q, ratio):
    """Deming line through (s, q) with error-variance ratio var(q)/var(s) = ``ratio``
    (odrpack); returns (beta0, beta1, sd0, sd1) of q = beta0 + beta1 s."""
    from odrpack import odr_fit

    ls = stats.linregress(s, q)
    res = None
    # odrpack's default of 50 iterations can run out on a wide, curved cloud (the points
    # of a stream's impact zone): then once more with room for 40 times as many
    for maxit in (50, 2000):
        res = odr_fit(lambda xx, b: b[0] + b[1] * xx, s, q,
                      np.array([ls.intercept, ls.slope]), weight_x=ratio, weight_y=1.0,
                      maxit=maxit)
        if res.success:
            break
    if not res.success:
        raise HeapflowError(f"Deming fit did not converge ({res.stopreason})")
    return res.beta[0], res.beta[1], res.sd_beta[0], res.sd_beta[1]


def fit_flux_slope(fields, confidence: float = 0.95, deming_ratio: float | None = None,
                   ci: str = "formal", n_boot: int = 200, seed: int = 0, **select):
    """Fit q = -A dh/dx + B (A, B in m^2/s) three ways.

    Returns ``{"methods": {name: {"A", "A_ci", "B", "B_ci", "method"}}, "n", "r",
    "deming_ratio", "noise_var_q", "noise_var_slope"}``, names ``ols_q_on_slope``,
    ``ols_slope_on_q``, ``deming``. ``deming_ratio`` = var(noise of q) / var(noise of
    dh/dx) ((m^2/s)^2); by default estimated with :func:`noise_variance`. ``ci``:
    ``"formal"`` (standard errors) or ``"bootstrap"`` (resampling whole frames).
    ``select``: see :func:`flux_slope_points`; ``x_range`` in the result: the bin centres
    used (m).
    """
    s, q, frame, (S, Q), x_range = flux_slope_points(fields, **select)
    n = s.size
    if n < 3 or np.ptp(s) == 0:
        raise HeapflowError(f"flux-slope fit: only {n} usable (slope, flux) points")
    vq, vs = noise_variance(Q), noise_variance(S)
    if deming_ratio is None:
        deming_ratio = vq / vs if (np.isfinite(vq) and np.isfinite(vs) and vs > 0) else \
            float(np.var(q) / np.var(s))
        ratio_src = "frame-to-frame noise"
    else:
        ratio_src = "given"
    ratio = float(deming_ratio)

    def estimates(s, q):
        a = stats.linregress(s, q)
        b = stats.linregress(q, s)
        ols = (-a.slope, a.stderr, a.intercept, a.intercept_stderr)
        inv = _line_from_slope_on_q(b, s.size)
        # the ratio in units of the data's spread: at the limits Deming is one of the OLS
        # lines (all the noise in q, or all in the slope) and ODR would be degenerate
        rel = ratio * np.var(s) / np.var(q) if np.var(q) > 0 else np.inf
        if rel > 1e8:
            dem = ols
        elif rel < 1e-8:
            dem = inv
        else:
            d0, d1, sd0, sd1 = _deming(s, q, ratio)
            dem = (-d1, sd1, d0, sd0)
        return {"ols_q_on_slope": ols, "ols_slope_on_q": inv, "deming": dem}, a.rvalue

    est, r = estimates(s, q)
    names = {
        "ols_q_on_slope": "ordinary least squares of q on dh/dx (biased low in A when "
                          "dh/dx is noisy)",
        "ols_slope_on_q": "ordinary least squares of dh/dx on q, inverted (biased high "
                          "in A when q is noisy)",
        "deming": f"Deming / orthogonal distance regression (odrpack), error-variance "
                  f"ratio {ratio:.3g} (m^2/s)^2 from {ratio_src}",
    }
    boot = None
    if ci == "bootstrap":
        rng = np.random.default_rng(seed)
        frames = np.unique(frame)
        idx_by_frame = {f: np.flatnonzero(frame == f) for f in frames}
        boot = {k: [] for k in est}
        for _ in range(n_boot):
            pick = rng.choice(frames, frames.size, replace=True)
            ii = np.concatenate([idx_by_frame[f] for f in pick])
            e, _ = estimates(s[ii], q[ii])
            for k, v in e.items():
                boot[k].append((v[0], v[2]))
    elif ci != "formal":
        raise HeapflowError(f"ci: must be 'formal' or 'bootstrap', got {ci!r}")
    methods = {}
    for k, (A, sA, B, sB) in est.items():
        if boot is None:
            A_ci, B_ci = _ci(A, sA, confidence, n - 2), _ci(B, sB, confidence, n - 2)
        else:
            arr = np.array(boot[k])
            lo, hi = 50 * (1 - confidence), 50 * (1 + confidence)
            A_ci = [float(np.percentile(arr[:, 0], lo)), float(np.percentile(arr[:, 0], hi))]
            B_ci = [float(np.percentile(arr[:, 1], lo)), float(np.percentile(arr[:, 1], hi))]
        methods[k] = {"A": float(A), "A_ci": A_ci, "B": float(B), "B_ci": B_ci,
                      "A_stderr": float(sA), "B_stderr": float(sB), "method": names[k]}
    return {"methods": methods, "n": int(n), "r": float(r), "deming_ratio": ratio,
            "x_range": x_range,
            "noise_var_q": vq, "noise_var_slope": vs, "confidence": confidence, "ci": ci}


def fit_front(t, x_front, width: float, confidence: float = 0.95, t_max: float | None = None,
              margin: float = 0.0, t_origin: float = 0.0, x_min: float = 0.0):
    """Fit x_f = sqrt(C (t - t0)) and x_f = k (t - t0)^n to the front positions with
    ``x_min`` <= x_f < W - ``margin`` (x_f > 0) and t > t0 = ``t_origin`` (and t <=
    ``t_max``). t0 is when the change reaches the heap (the fields' ``feed_delay``; 0: at
    the feed change, the paper's x_f = sqrt(C t)); ``x_min`` leaves out the fronts still
    inside the stream's impact zone. Returns ``{"C": {...}, "exponent": {...},
    "prefactor": k, "n": points, "t_origin": t0, "x_window": [x_min, W - margin],
    "x_range": [first, last fitted x_f]}``; C in m^2/s, k in m s^-n."""
    t = np.asarray(t, dtype=float) - float(t_origin)
    xf = np.asarray(x_front, dtype=float)
    ok = np.isfinite(xf) & (t > 0) & (xf > 0) & (xf >= x_min - 1e-12) & (xf < width - margin)
    if t_max is not None:
        ok &= t <= t_max - float(t_origin)
    tt, xx = t[ok], xf[ok]
    if tt.size < 3:
        raise HeapflowError(f"front fit: only {tt.size} times with the front inside the heap")
    c0 = float(np.mean(xx**2 / tt))
    popt, pcov = optimize.curve_fit(lambda tv, C: np.sqrt(C * tv), tt, xx, p0=[c0])
    C, sC = float(popt[0]), float(np.sqrt(pcov[0, 0]))
    lr = stats.linregress(np.log(tt), np.log(xx))
    n = tt.size
    return {
        "C": {"value": C, "ci": _ci(C, sC, confidence, n - 1), "stderr": sC,
              "method": "nonlinear least squares of x_f = sqrt(C t) (scipy curve_fit)"},
        "exponent": {"value": float(lr.slope), "ci": _ci(lr.slope, lr.stderr, confidence,
                                                        n - 2),
                     "stderr": float(lr.stderr),
                     "method": "least squares of log x_f = log k + n log t (linregress)"},
        "prefactor": float(np.exp(lr.intercept)), "n": int(n),
        "t_range": [float(tt.min() + t_origin), float(tt.max() + t_origin)],
        "t_origin": float(t_origin),
        "x_window": [float(x_min), float(width - margin)],
        "x_range": [float(xx.min()), float(xx.max())],
    }


def front_window_spread(t, x_front, width: float, x_min: float, step: float | None = None,
                        t_origin: float = 0.0, n_steps: int = 3) -> dict:
    """How C and the exponent of :func:`fit_front` move with the fit window: fits with
    the lower bound at ``x_min + i step`` and the upper one at ``W - j step`` (i, j = 0 ..
    ``n_steps - 1``; ``step`` default W / 10), each with at least 3 points. Returns
    ``{"windows": [[lo, hi, C, n, points], ...], "C": [min, max], "exponent": [min,
    max], "C_std", "exponent_std", "n_windows"}``; beside the formal interval of one
    window it shows how much the result depends on that choice."""
    step = 0.1 * width if step is None else float(step)
    rows = []
    for i in range(n_steps):
        for j in range(n_steps):
            lo, margin = x_min + i * step, j * step
            if lo >= width - margin:
                continue
            try:
                ff = fit_front(t, x_front, width, t_origin=t_origin, x_min=lo, margin=margin)
            except (HeapflowError, RuntimeError, ValueError):
                continue
            rows.append([lo, width - margin, ff["C"]["value"], ff["exponent"]["value"],
                         ff["n"]])
    if not rows:
        nan = float("nan")
        return {"windows": [], "C": [nan, nan], "exponent": [nan, nan], "C_std": nan,
                "exponent_std": nan, "n_windows": 0, "step": step}
    arr = np.array(rows, float)
    return {"windows": [[float(v) for v in r[:4]] + [int(r[4])] for r in rows],
            "C": [float(arr[:, 2].min()), float(arr[:, 2].max())],
            "exponent": [float(arr[:, 3].min()), float(arr[:, 3].max())],
            "C_std": float(arr[:, 2].std()), "exponent_std": float(arr[:, 3].std()),
            "n_windows": len(rows), "step": step}


#: Default windows of the mean angles (s): alpha_1 averages alpha_bar(t) over the last
#: STEADY_WINDOW before the change, alpha_w over +-WALL_WINDOW around the front's arrival.
STEADY_WINDOW = 0.5
WALL_WINDOW = 0.05


def mean_slopes(fields, final_fraction: float = 0.1, steady_window: float = STEADY_WINDOW,
                wall_window: float = WALL_WINDOW):
    """alpha_1, alpha_w, alpha_2 (degrees) from ``mean_slope(t)`` and ``x_front(t)``.

    alpha_1: mean over the q1 steady state just before the change, the frames with
    -``steady_window`` <= t <= 0, but at most the last half of the record before the
    change (the value at the first time if the record starts after the change); alpha_w:
    mean over the frames within +-``wall_window`` of the first time the front reaches the
    endwall (interpolated at that time when no frame is that close; NaN if the front
    does not arrive); alpha_2: mean over the last ``final_fraction`` of the record after
    the front reached the wall (the last sample if that is empty). Also returns the
    windows used and how many frames each averaged."""
    t = fields["t"].values
    a = fields["mean_slope"].values
    W = float(fields.attrs["width"])
    xf = fields["x_front"].values
    t_lo = max(0.5 * min(t[0], 0.0), -steady_window)
    before = (t <= 0) & (t >= t_lo) & np.isfinite(a)
    a1 = float(np.mean(a[before])) if before.any() else float(a[np.isfinite(a)][0])
    tol = float(fields["x"].values[1] - fields["x"].values[0]) / 2 if fields.sizes["x"] > 1 \
        else 0.0
    tw = wall_arrival_time(t, xf, W, tol=tol)
    near = (np.abs(t - tw) <= wall_window + 1e-9) & np.isfinite(a) if np.isfinite(tw) \
        else np.zeros(t.size, dtype=bool)
    if near.any():
        aw = float(np.mean(a[near]))
    else:
        aw = float(np.interp(tw, t, a)) if np.isfinite(tw) else float("nan")
    t_end = t[-1]
    t_start = max(t_end - final_fraction * (t_end - t[0]), tw if np.isfinite(tw) else -np.inf)
    late = (t >= t_start) & np.isfinite(a)
    a2 = float(np.mean(a[late])) if late.any() else float(a[np.isfinite(a)][-1])
    return {"a_1": a1, "a_w": aw, "a_2": a2, "t_wall": tw,
            "windows": {"a_1": [float(t_lo), 0.0], "a_1_frames": int(before.sum()),
                        "a_w": [float(tw - wall_window), float(tw + wall_window)],
                        "a_w_frames": int(near.sum()), "a_2": [float(t_start), float(t_end)],
                        "a_2_frames": int(late.sum())}}


def _fit_range_entry(fields) -> dict:
    a = fields.attrs
    W = float(a["width"])
    if "fit_x_min" in a:
        lo, hi, how = float(a["fit_x_min"]), float(a["fit_x_max"]), str(a["fit_range_source"])
        xi = float(a.get("impact_zone_end", lo))
    else:  # fields from an older analysis: the impact zone now
        xi = impact_zone_end(fields) if "slope" in fields else \
            float(a.get("feed_zone_width", 0.0))
        lo, hi, how = xi, W, "from the data: the end of the stream's impact zone to W"
    out = {"x_min": lo, "x_max": hi, "impact_zone_end": xi, "unit": "m", "method": how,
           "applies_to": "alpha_bar(t) (alpha_1, alpha_w, alpha_2), the flux-slope fit and "
                         "the front fit's lower bound"}
    if "impact_zone_plateau" in a:
        out["impact_zone"] = {"end": xi, "plateau": float(a["impact_zone_plateau"]),
                              "tolerance": float(a["impact_zone_tolerance"]),
                              "unit": "m; deg", "rule": str(a.get("impact_zone_rule", ""))}
        if "local_angle_mean" in fields:
            out["impact_zone"]["profile"] = {
                "x": [float(v) for v in fields["x"].values],
                "angle": [float(v) for v in fields["local_angle_mean"].values]}
    return out


def time_origin_entry(fields) -> dict:
    """The time origin t0 of the front fit and the model, with a one-line statement of
    where it comes from (the fields' ``feed_delay`` and ``feed_delay_source``)."""
    a = fields.attrs
    t0 = float(a.get("feed_delay", 0.0))
    src = str(a.get("feed_delay_source", "") or "the fields' feed_delay")
    what = (f"t0 = {t0:.4g} s after the feed change (t = 0), when the change reaches the "
            f"heap; feed delay {src}")
    return {"value": t0, "unit": "s", "method": what}


def fit_all(fields, confidence: float = 0.95, method: str = "deming",
            deming_ratio: float | None = None, include_feed_zone: bool = False,
            ci: str = "formal", fit_range: tuple[float, float] | None = None,
            **select) -> dict:
    """Everything the paper measures, as a JSON-ready dict.

    ``A``, ``B`` (m^2/s): ``{"value", "ci", "method"}`` from the flux-slope fit ``method``
    (``deming``, ``ols_q_on_slope`` or ``ols_slope_on_q``; all three are under
    ``flux_slope``); ``C`` (m^2/s) and ``exponent`` from the front; ``C_eq2`` from Eq. 2
    with the measured angles; ``a_1``, ``a_w``, ``a_2`` (degrees); ``t_wall`` (s);
    ``q1``, ``q2`` (m^2/s).

    The stream's impact zone (the fields' ``fit_x_min``, found in the data by the
    analysis, or ``fit_range`` (m, m) given here) is left out of the angles, the
    flux-slope fit and the front fit (fronts inside it); ``fit_range``,
    ``time_origin`` and ``front`` (its x window, the x range of the fitted fronts and the
    spread of C and n over a set of windows, :func:`front_window_spread`) say what was
    used. A time axis that does not increase is an error.
    """

    require_increasing(fields["t"].values, str(fields.attrs.get("source") or "fields"))
    if fit_range is not None:

        fields = apply_fit_range(fields.copy(), fit_range)
    methods = ("deming", "ols_q_on_slope", "ols_slope_on_q")
    if method not in methods:
        raise HeapflowError(f"method: must be one of {', '.join(methods)}")
    nan = float("nan")
    if "flux" in fields and "slope" in fields:
        fs = fit_flux_slope(fields, confidence=confidence, deming_ratio=deming_ratio, ci=ci,
                            include_feed_zone=include_feed_zone, **select)
        m = fs["methods"][method]
        A = {"value": m["A"], "ci": m["A_ci"], "method": method, "unit": "m^2/s"}
        B = {"value": m["B"], "ci": m["B_ci"], "method": method, "unit": "m^2/s"}
    else:  # surface-only fields (video of an experiment): no flux-slope relation
        fs = {}
        why = "no flux in these fields (surface only)"
        A = {"value": nan, "ci": [nan, nan], "method": why, "unit": "m^2/s"}
        B = {"value": nan, "ci": [nan, nan], "method": why, "unit": "m^2/s"}
    out = {
        "A": A, "B": B,
        "flux_slope": fs,
        "q1": transition_rates(fields)[0], "q2": transition_rates(fields)[1],
        "width": float(fields.attrs["width"]),
    }
    ms = mean_slopes(fields)
    win = ms["windows"]
    for k in ("a_1", "a_w", "a_2"):
        out[k] = {"value": ms[k], "unit": "deg", "window": win[k],
                  "frames": win[f"{k}_frames"]}
    out["a_1"]["method"] = "mean of alpha_bar(t) over the steady q1 state before t = 0"
    out["a_w"]["method"] = (f"mean of alpha_bar(t) within +-{WALL_WINDOW:g} s of the time "
                            "x_f reaches the endwall")
    out["a_2"]["method"] = "mean of alpha_bar(t) over the last 10 % of the record"
    out["t_wall"] = {"value": ms["t_wall"], "unit": "s"}
    out["fit_range"] = _fit_range_entry(fields)
    settings = {k: fields.attrs[k] for k in ("time_step", "time_step_tc", "preparation")
                if k in fields.attrs}
    if settings:
        out["run_settings"] = settings
    out["time_origin"] = time_origin_entry(fields)
    x_lo = out["fit_range"]["x_min"]
    try:
        t0 = float(fields.attrs.get("feed_delay", 0.0))
        ff = fit_front(fields["t"].values, fields["x_front"].values, out["width"],
                       confidence=confidence, t_origin=t0, x_min=x_lo)
        out["C"] = {**ff["C"], "unit": "m^2/s"}
        out["exponent"] = {**ff["exponent"], "unit": "1"}
        dx = float(fields["x"].values[1] - fields["x"].values[0]) \
            if fields.sizes["x"] > 1 else 0.0
        step = max(dx, 0.1 * out["width"])
        out["front"] = {"prefactor": ff["prefactor"], "n": ff["n"], "t_range": ff["t_range"],
                        "t_origin": t0, "x_window": ff["x_window"], "x_range": ff["x_range"],
                        "spread": front_window_spread(fields["t"].values,
                                                      fields["x_front"].values, out["width"],
                                                      x_lo, step=step, t_origin=t0)}
        if t0 > 0:
            out["C"]["method"] += (f"; t from the arrival of the change on the heap, "
                                   f"{t0:.3g} s after the feed change")
    except HeapflowError as exc:
        out["C"] = {"value": nan, "ci": [nan, nan], "method": str(exc), "unit": "m^2/s"}
        out["exponent"] = {"value": nan, "ci": [nan, nan], "method": str(exc), "unit": "1"}
    out["C_eq2"] = {"value": wedge_constant(out["q1"], out["q2"], ms["a_1"], ms["a_w"]),
                    "method": "Eq. 2 with the measured q1, q2, alpha_1, alpha_w",
                    "unit": "m^2/s"}
    out.update(_wedge_tip_fit(fields, out, ms, confidence, x_lo))
    return out


def _wedge_tip_fit(fields, out: dict, ms: dict, confidence: float, x_lo: float = 0.0) -> dict:
    """C and the exponent of the wedge's tip, x_tip = x_f + (d/2) / |tan alpha_w - tan
    alpha_1|: the paper's front is where h~ has fallen to d/2, which on a straight wedge
    (Eq. 2's geometry) lies that far behind the tip. The lag is constant, so on a heap
    whose fronts are not long compared with it (a few cm at W = 0.3 m) the d/2 front
    grows faster than sqrt(t); the tip does not."""
    nan = float("nan")
    t0 = float(fields.attrs.get("feed_delay", 0.0))
    thr = float(fields.attrs.get("front_threshold", float("nan")))
    a1, aw = ms["a_1"], ms["a_w"]
    dtan = abs(math.tan(math.radians(aw)) - math.tan(math.radians(a1))) \
        if math.isfinite(a1) and math.isfinite(aw) else nan
    why = None
    if not (math.isfinite(dtan) and dtan > 0 and math.isfinite(thr)):
        why = "wedge tip: needs alpha_1, alpha_w and the front threshold"
    else:
        lag = thr / dtan
        W = out["width"]
        xf = fields["x_front"].values
        tip = np.where(np.isfinite(xf) & (xf < W), xf + lag, np.nan)
        try:
            ff = fit_front(fields["t"].values, tip, W, confidence=confidence, t_origin=t0,
                           x_min=x_lo + lag)
        except HeapflowError as exc:
            why = f"wedge tip: {exc}"
    if why is not None:
        return {"C_tip": {"value": nan, "ci": [nan, nan], "method": why, "unit": "m^2/s"},
                "exponent_tip": {"value": nan, "ci": [nan, nan], "method": why, "unit": "1"}}
    how = (f"x_tip = x_f + (d/2) / |tan alpha_w - tan alpha_1| = x_f + {lag:.3g} m, "
           f"t from {t0:.3g} s")
    return {"C_tip": {**ff["C"], "unit": "m^2/s", "method": ff["C"]["method"] + "; " + how},
            "exponent_tip": {**ff["exponent"], "unit": "1",
                             "method": ff["exponent"]["method"] + "; " + how},
            "front_tip_lag": {"value": lag, "unit": "m"},
            "front_tip_sqrt": tip_square_law(fields["t"].values, tip, W, t0, x_lo + lag)}


def tip_square_law(t, x_tip, width: float, t_origin: float, x_min: float) -> dict:
    """The sqrt law x_tip = sqrt(C (t - t0)) with its origin free: the least-squares line
    x_tip^2 = C (t - t0) through the fronts of the front fit's window (t > ``t_origin``,
    ``x_min`` <= x_tip < W). A free power law with its origin pinned at the change's
    arrival is sensitive to that origin; this fit says whether the fronts lie on a sqrt
    law at all (r^2) and where it starts. Returns {"C" (m^2/s), "t_origin" (s), "r2",
    "n"}."""
    from scipy.stats import linregress

    t = np.asarray(t, dtype=float)
    x = np.asarray(x_tip, dtype=float)
    ok = np.isfinite(x) & (t > t_origin) & (x >= x_min - 1e-12) & (x < width)
    nan = float("nan")
    if ok.sum() < 3:
        return {"C": nan, "t_origin": nan, "r2": nan, "n": int(ok.sum()), "unit": "m^2/s, s"}
    r = linregress(t[ok], x[ok] ** 2)
    return {"C": float(r.slope), "t_origin": float(-r.intercept / r.slope),
            "r2": float(r.rvalue**2), "n": int(ok.sum()), "unit": "m^2/s, s"}


def fit_notes(fit: dict, width: int = 80) -> list[str]:
    """Lines (at most ``width`` columns) that say what the fit used: the time origin, the
    x range of the angle and flux-slope fits (and the impact zone left out), and the front
    fit's window with the spread of C and n over the other windows."""
    import textwrap

    lines = []
    if fit.get("incomplete_run"):
        lines.append(fit["incomplete_run"])
    rs = fit.get("run_settings") or {}
    if rs:
        step = (f"time step dt = {rs['time_step'] * 1e6:.4g} us"
                + (f" = t_c/{rs['time_step_tc']:.4g}" if "time_step_tc" in rs else "")
                if "time_step" in rs else "time step not recorded")
        lines.append(f"run: {step}; preparation: {rs.get('preparation', 'not recorded')}.")
    to = fit.get("time_origin")
    if to:
        lines.append(f"time origin: {to['method']}.")
    fr = fit.get("fit_range")
    if fr:
        lines.append(
            f"angle and flux-slope fits over x = {100 * fr['x_min']:.3g}..{100 * fr['x_max']:.3g}"
            f" cm ({fr['method']}; impact zone of the stream up to "
            f"{100 * fr['impact_zone_end']:.3g} cm"
            + (f", where the time-averaged local angle reaches the downstream plateau "
               f"{fr['impact_zone']['plateau']:.1f} +- {fr['impact_zone']['tolerance']:.1f}"
               " deg" if fr.get("impact_zone") else "") + ")"
            + ("." if fr["method"].startswith("given") else
               "; --fit-range X0:X1 overrides it."))
    wins = [(k, lab, fit[k]) for k, lab in (("a_1", "alpha_1"), ("a_w", "alpha_w"),
                                            ("a_2", "alpha_2"))
            if isinstance(fit.get(k), dict) and fit[k].get("window")
            and all(math.isfinite(v) for v in fit[k]["window"])]
    if wins:
        lines.append("angle windows: " + "; ".join(
            f"{lab} t = {e['window'][0]:.3g}..{e['window'][1]:.3g} s ({e['frames']} frames)"
            for _, lab, e in wins) + ".")
    fs = (fit.get("flux_slope") or {}).get("x_range")
    if fs and all(math.isfinite(v) for v in fs):
        lines.append(f"flux-slope points from the bins at x = {100 * fs[0]:.3g}.."
                     f"{100 * fs[1]:.3g} cm.")
    f = fit.get("front")
    if f:
        w, r, tr = f["x_window"], f["x_range"], f["t_range"]
        line = (f"front fit: {f['n']} fronts with {100 * w[0]:.3g} <= x_f < "
                f"{100 * w[1]:.3g} cm (fitted x_f = {100 * r[0]:.3g}..{100 * r[1]:.3g} cm, "
                f"t = {tr[0]:.3g}..{tr[1]:.3g} s)")
        sp = f.get("spread") or {}
        if sp.get("n_windows", 0) > 1:
            line += (f"; over {sp['n_windows']} windows (bounds moved by up to "
                     f"{2 * 100 * sp['step']:.3g} cm): C = {sp['C'][0]:.3g}..{sp['C'][1]:.3g}"
                     f" m^2/s, n = {sp['exponent'][0]:.3g}..{sp['exponent'][1]:.3g}")
        else:
            line += "; too few fronts to vary the window"
        lines.append(line + ".")
    out = []
    for ln in lines:
        out += textwrap.wrap(ln, width, subsequent_indent="    ")
    return out


def compare_with_model(fields, model, t_min: float = 0.0) -> dict:
    """RMS differences between measured and modelled ``q_dev`` (m^2/s), ``h_dev`` (m) and
    ``mean_slope`` (degrees) on the measured grid for t > ``t_min`` (the model is
    interpolated linearly in x and t; points outside the model's range are left out)."""
    out = {}
    t = fields["t"].values
    sel = t > t_min
    for var in ("q_dev", "h_dev", "mean_slope"):
        if var not in fields or var not in model:
            continue
        meas = fields[var].isel(t=np.flatnonzero(sel))
        coords = {"t": meas["t"]}
        if "x" in meas.dims:
            coords["x"] = meas["x"]
        pred = model[var].interp(**coords)
        d = (meas - pred).values
        d = d[np.isfinite(d)]
        out[var] = float(np.sqrt(np.mean(d**2))) if d.size else float("nan")
    return out


def _fmt(v, unit=""):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    if unit == "deg":
        return f"{v:.2f}"
    return f"{v:.4g}"


_SHORT = {
    "A": None, "B": None,
    "C": "fit x_f = sqrt(C t)", "C_eq2": "Eq. 2, measured angles",
    "exponent": "fit x_f = k t^n (log-log)", "a_1": "mean before t = 0",
    "C_tip": "wedge tip x_f + (d/2)/dtan", "exponent_tip": "wedge tip, log-log",
    "a_w": "at front arrival at W", "a_2": "mean over last 10 %",
}
_METHOD_LABEL = {"deming": "Deming (ODR)", "ols_q_on_slope": "OLS q on dh/dx",
                 "ols_slope_on_q": "OLS dh/dx on q"}


def results_table(fit: dict) -> list[tuple[str, str, str, str, str]]:
    """Rows (quantity, measured, CI, paper, method) of the fitted values beside the
    paper's (short method labels; the full descriptions are in ``fit[key]["method"]``)."""
    rows = []

    def row(key, label, unit, paper):
        e = fit.get(key) or {}
        v = e.get("value")
        ci = e.get("ci")
        ci_s = f"[{_fmt(ci[0], unit)}, {_fmt(ci[1], unit)}]" if ci else ""
        how = _SHORT.get(key) or _METHOD_LABEL.get(e.get("method", ""), e.get("method", ""))
        if isinstance(v, float) and not math.isfinite(v) and e.get("method"):
            how = e["method"] if key in ("C", "exponent") else how
        rows.append((f"{label} ({unit})" if unit else label, _fmt(v, unit), ci_s,
                     _fmt(paper, unit) if paper is not None else "", how))

    row("A", "A", "m^2/s", PAPER["A"])
    row("B", "B", "m^2/s", PAPER["B"])
    row("C", "C", "m^2/s", PAPER["C"])
    row("C_eq2", "C (Eq. 2)", "m^2/s", PAPER["C"])
    row("exponent", "front exponent n", "", PAPER["exponent"])
    if "C_tip" in fit:
        row("C_tip", "C (wedge tip)", "m^2/s", PAPER["C"])
        row("exponent_tip", "exponent n (wedge tip)", "", PAPER["exponent"])
    row("a_1", "alpha_1", "deg", PAPER["a_1"])
    row("a_w", "alpha_w", "deg", PAPER["a_w"])
    row("a_2", "alpha_2", "deg", None)
    for name, m in (fit.get("flux_slope") or {}).get("methods", {}).items():
        if name == fit["A"]["method"]:
            continue
        rows.append(("A (m^2/s)", _fmt(m["A"]),
                     f"[{_fmt(m['A_ci'][0])}, {_fmt(m['A_ci'][1])}]", _fmt(PAPER["A"]),
                     _METHOD_LABEL.get(name, name)))
    return rows


def print_table(fit: dict, console=None, title: str | None = None) -> None:
    """Print the fitted A, B, C, front exponent, alpha_1, alpha_w, alpha_2 beside the
    paper's values (Fig. 3: A = 0.028 m^2/s, B = -0.015 m^2/s, alpha_1 = 27.9 deg,
    alpha_w = 29.7 deg; C from Eq. 2 with those; exponent 1/2)."""
    from rich.console import Console
    from rich.table import Table

    console = console or Console()
    fs = fit.get("flux_slope") or {}
    tab = Table(title=title or "heapflow fit beside the paper (Xiao et al., Fig. 3: DEM, "
                "11 -> 35 cm^2/s)")
    for col in ("quantity", "measured", f"{int(100 * fs.get('confidence', 0.95))} % CI",
                "paper", "method"):
        tab.add_column(col, overflow="fold", no_wrap=col != "method")
    for r in results_table(fit):
        tab.add_row(*r)
    console.print(tab)
    if fs:
        console.print(
            f"flux-slope points: {fs['n']}, correlation r = {fs['r']:.3f}; the paper's "
            "inset plots tan(alpha) = -dh/dx against q."
        )


def predict_model(fields, fit: dict, variant: str = "moving-front", **kw):
    """The continuum model (:func:`heapflow.model.solve`) of this transition with the
    fitted A, B and the measured alpha_1, alpha_w, on the measured times t >= feed_delay
    and the measured x bins; a Dataset with the fields' variable names (``q_dev``,
    ``h_dev``, ``x_front``, ``mean_slope``). The model's step starts when the change
    reaches the heap, at the fields' ``feed_delay`` after the feed change. The model's mean
    slope is fitted beyond the feed zone, like the measured one; its front threshold is the
    measured one (d/2)."""
    from ..model import Numerics, solve

    a1, aw = fit["a_1"]["value"], fit["a_w"]["value"]
    if not (math.isfinite(a1) and math.isfinite(aw)):
        raise HeapflowError("model: alpha_w is unknown (the measured front never reached "
                            "the endwall), so Eq. 2 cannot give C")
    t = fields["t"].values
    t0 = float(fields.attrs.get("feed_delay", 0.0))  # the change reaches the heap at t0
    opts = dict(
        width=float(fields.attrs["width"]),
        feed=transition_rates(fields),
        A=fit["A"]["value"], B=fit["B"]["value"], alpha1=a1, alpha_w=aw,
        times=t[t >= t0] - t0, nx=int(fields.sizes["x"]),
        feed_zone_width=float(fields.attrs.get("feed_zone_width", 0.0)),
        slope_fit="beyond-feed-zone",
        numerics=Numerics(front_threshold=float(fields.attrs.get("front_threshold", 1e-3))),
    )
    opts.update(kw)
    try:
        out = solve(variant, **opts)
    except HeapflowError as exc:
        raise HeapflowError(
            f"model with the fitted constants (A = {opts['A']:.3g} m^2/s, alpha_1 = "
            f"{a1:.2f} deg, alpha_w = {aw:.2f} deg): {exc}") from None
    if t0 > 0 and "t" in out.coords:
        out = out.assign_coords(t=out["t"].values + t0)
        out.attrs["feed_delay"] = t0
    return out
