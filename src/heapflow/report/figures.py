"""The paper's figures from measured fields (and optionally a model), PNG and PDF.

* :func:`figure_wedge` (Figs. 1 and 2): (a) h~ profiles at a series of times, (b) h(t) at
  equally spaced x with the front arrival marked, (c) x_f(t) with the sqrt(C t) curve,
  (d) the mean slope alpha_bar(t) with alpha_1, alpha_w, alpha_2.
* :func:`figure_transition` (Fig. 3): (a) q~/q~2 and (b) h~ / (W (tan alpha_w - tan
  alpha_1)) profiles, measured (symbols) against the model (lines), (c) the flux-slope
  scatter tan(alpha) against q with the fitted lines, (d) alpha_bar(t) measured against
  the model.

Measured and modelled fields share variable names (docs/contracts.md), so a model Dataset
goes wherever a measured one does. Files are written atomically.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..io.atomic import atomic_path

#: Times of the paper's Fig. 3 profiles as fractions of the wall-arrival time (3.8 s).
PAPER_TIME_FRACTIONS = (0.0, 0.25 / 3.8, 0.75 / 3.8, 2.0 / 3.8, 1.0, 9.8 / 3.8)


def _plt():
    import matplotlib.pyplot as plt  # the user's backend (the CLI picks Agg headless)

    return plt


def save_figure(fig, stem: str | Path, formats=("png", "pdf"), dpi: int = 150) -> list[Path]:
    """Write ``stem.png`` and ``stem.pdf`` atomically, with the provenance in their
    metadata (:func:`heapflow.provenance.figure_metadata`); returns the paths."""
    from ..provenance import figure_metadata, provenance

    prov = provenance()
    stem = Path(stem)
    out = []
    for fmt in formats:
        path = stem.with_suffix(f".{fmt}")
        with atomic_path(path, suffix=f".{fmt}") as tmp:
            fig.savefig(tmp, format=fmt, dpi=dpi, bbox_inches="tight",
                        metadata=figure_metadata(fmt, prov))
        out.append(path)
    return out


def profile_times(fields, t_wall: float | None = None, n: int | None = None):
    """Times for profile panels: the paper's Fig. 3 times scaled to this run's wall-arrival
    time (or to the record length), snapped to sampled times, without repeats. They
    start when the change reaches the heap (the fields' ``feed_delay`` after the feed
    change, 0 when not recorded): nothing earlier is drawn."""
    t = fields["t"].values
    t0 = float(fields.attrs.get("feed_delay", 0.0) or 0.0)
    tpos = t[t >= t0 - 1e-9]
    if tpos.size == 0:
        tpos = t
    start = max(float(tpos[0]), 0.0)
    if t_wall is None or not np.isfinite(t_wall) or t_wall <= start:
        t_wall = start + (tpos[-1] - start) / PAPER_TIME_FRACTIONS[-1]
    want = [start + f * (t_wall - start) for f in PAPER_TIME_FRACTIONS]
    if n is not None:
        want = list(np.linspace(start, tpos[-1], n))
    picks = []
    for w in want:
        if w > tpos[-1] + 1e-9:
            w = tpos[-1]
        j = int(np.argmin(np.abs(tpos - w)))
        if not picks or tpos[j] != picks[-1]:
            picks.append(float(tpos[j]))
    return picks


def _ylim_beyond_feed_zone(ax, fields, curves, pad: float = 0.08) -> None:
    """y-range of profile panels from the heap beyond the insertion columns (x greater
    than the feed-zone width): the feed zone's values may leave the frame."""
    x = fields["x"].values
    x0 = float(fields.attrs.get("feed_zone_width", 0.0))
    sel = x > x0
    vals = [np.asarray(c)[sel] for c in curves if np.asarray(c).shape == x.shape]
    vals = [v[np.isfinite(v)] for v in vals]
    vals = [v for v in vals if v.size]
    if not vals:
        return
    lo = min(float(v.min()) for v in vals)
    hi = max(float(v.max()) for v in vals)
    span = hi - lo if hi > lo else max(abs(hi), 1e-12)
    ax.set_ylim(lo - pad * span, hi + pad * span)


def _legend_outside(ax, ncols: int = 3, **kw) -> None:
    """A legend below the axes (under the x label), clear of the data."""
    kw.setdefault("fontsize", 7)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.17), borderaxespad=0.0,
              ncols=ncols, frameon=False, **kw)


def _spread(values, min_gap: float) -> list[float]:
    """Label positions near ``values`` (any order) at least ``min_gap`` apart, in the
    input order."""
    order = np.argsort(values)
    out = np.asarray(values, dtype=float)[order].copy()
    for k in range(1, out.size):
        out[k] = max(out[k], out[k - 1] + min_gap)
    shift = (out - np.asarray(values, dtype=float)[order]).mean() if out.size else 0.0
    out -= max(shift, 0.0) / 2  # centre the block on the curves it labels
    for k in range(1, out.size):
        out[k] = max(out[k], out[k - 1] + min_gap)
    res = np.empty_like(out)
    res[order] = out
    return list(res)


def _t_wall(fields, fit):
    if fit is not None and fit.get("t_wall", {}).get("value") is not None:
        v = fit["t_wall"]["value"]
        return float(v) if v is not None else float("nan")
    from ..analysis.fits import mean_slopes

    return mean_slopes(fields)["t_wall"]


def _tlabel(t: float) -> str:
    return f"t = {0.0 if abs(t) < 5e-3 else t:.2f} s"


def _feed_line(ax, fields):
    x0 = float(fields.attrs.get("feed_zone_width", 0.0))
    if x0 > 0:
        ax.axvline(x0, color="0.4", ls="--", lw=0.8, label="feed zone edge")


def _colors(n):
    plt = _plt()
    cmap = plt.get_cmap("viridis")
    return [cmap(v) for v in np.linspace(0.0, 0.9, max(n, 1))]


def _sel(ds, var, t):
    """``ds[var]`` at time t (nearest sample for measured, linear for model)."""
    da = ds[var]
    if "t" not in da.dims:
        return da
    return da.interp(t=t) if ds.attrs.get("kind") != "measured" else da.sel(t=t,
                                                                        method="nearest")


def figure_wedge(fields, fit: dict | None = None, n_positions: int = 8, times=None):
    """Figs. 1/2-style panels from measured fields; returns the matplotlib Figure."""
    from ..analysis.fits import fit_front

    plt = _plt()
    W = float(fields.attrs["width"])
    t = fields["t"].values
    tw = _t_wall(fields, fit)
    times = profile_times(fields, tw) if times is None else list(times)
    fig, axs = plt.subplots(2, 2, figsize=(12, 10), constrained_layout=True)
    q1, q2 = float(fields.attrs["q1"]), float(fields.attrs["q2"])
    fig.suptitle(f"Wedge propagation, q1 = {q1 * 1e4:.3g} cm$^2$/s -> q2 = "
                 f"{q2 * 1e4:.3g} cm$^2$/s, W = {W:.3g} m")

    # (a) h~ profiles
    ax = axs[0, 0]
    curves = []
    for c, ti in zip(_colors(len(times)), times, strict=True):
        y = 1e3 * _sel(fields, "h_dev", ti).values
        curves.append(y)
        ax.plot(fields["x"], y, "o-", ms=2.5, lw=0.8, color=c, label=_tlabel(ti))
    _feed_line(ax, fields)
    ax.axhline(0, color="0.7", lw=0.6)
    ax.set(xlabel="x (m)", ylabel=r"$\tilde h$ (mm)", title="(a) surface deviation",
           xlim=(0, W))
    _ylim_beyond_feed_zone(ax, fields, curves)
    _legend_outside(ax)

    # (b) h(t) at equally spaced x, front arrival marked
    ax = axs[0, 1]
    x = fields["x"].values
    xs = np.linspace(x[0], x[-1], n_positions + 2)[1:-1]
    xf = fields["x_front"].values
    h = fields["surface_height"]
    from ..analysis.fits import transition_rates

    vr1 = transition_rates(fields)[0] / W
    labels = []
    for c, xi in zip(_colors(n_positions), xs, strict=True):
        hi = h.sel(x=xi, method="nearest").values
        xb = float(h.sel(x=xi, method="nearest")["x"])
        ax.plot(t, hi, "-", lw=1.0, color=c)
        if np.isfinite(hi[-1]):
            labels.append((float(hi[-1]), f"x = {xb * 100:.3g} cm", c))
        h0 = float(np.interp(0.0, t, hi))
        ax.plot(t, h0 + vr1 * t, "--", lw=0.6, color=c)
        hit = np.flatnonzero(np.nan_to_num(xf, nan=-1.0) >= xb)
        if hit.size:
            j = hit[0]
            ax.plot(t[j], hi[j], "o", mfc="none", mec="k", ms=6)
    ax.plot([], [], "o", mfc="none", mec="k", label="wedge front")
    ax.plot([], [], "--", color="0.5", lw=0.6, label=r"$h(x,0) + v_{r1} t$")
    ax.set(xlabel="t (s)", ylabel="h (m)", title="(b) surface height at fixed x")
    ax.set_xlim(t[0], t[-1])
    lo, hi_ = ax.get_ylim()
    ys = _spread([v for v, _, _ in labels], 0.05 * (hi_ - lo))
    for (_, text, c), y in zip(labels, ys, strict=True):  # beside the frame, apart
        ax.annotate(text, (1.01, y), xycoords=("axes fraction", "data"), fontsize=7,
                    va="center", color=c, annotation_clip=False)
    _legend_outside(ax, ncols=2)

    # (c) front position
    ax = axs[1, 0]
    # everything starts when the change reaches the heap (t0 = the fields' feed delay)
    t0 = float(fields.attrs.get("feed_delay", 0.0))
    after = t >= t0 - 1e-9
    ax.plot(t[after], xf[after], "o", ms=3, mfc="none", color="C0", label=r"measured $x_f$")
    tt = np.linspace(t0, t[-1], 300)
    ts = tt - t0
    lab_t = "t" if t0 == 0 else "(t - t_0)"
    C = None
    if fit is not None and fit.get("C", {}).get("value") is not None:
        C = fit["C"]["value"]
    else:
        try:
            C = fit_front(t, xf, W, t_origin=t0)["C"]["value"]
        except Exception:
            C = None
    if C is not None and math.isfinite(C):
        ax.plot(tt, np.minimum(np.sqrt(C * ts), W), "-", color="C1",
                label=rf"$\sqrt{{C {lab_t}}}$, C = {C:.3g} m$^2$/s (fit)")
    if fit is not None:
        ct = fit.get("C_tip", {}).get("value")
        lag = fit.get("front_tip_lag", {}).get("value")
        if ct is not None and lag is not None and math.isfinite(ct) and ct > 0:
            ax.plot(tt, np.clip(np.sqrt(ct * ts) - lag, 0, W), "--", color="C4",
                    label=rf"wedge tip fit minus its lag {100 * lag:.2g} cm, "
                          rf"C = {ct:.3g} m$^2$/s")
        ce = fit.get("C_eq2", {}).get("value")
        if ce is not None and math.isfinite(ce) and ce > 0:
            ax.plot(tt, np.minimum(np.sqrt(ce * ts), W), ":", color="C2",
                    label=rf"Eq. 2, C = {ce:.3g} m$^2$/s")
    if t0 > 0:
        ax.axvline(t0, color="0.8", lw=0.6, label=f"change reaches the heap, {t0:.2f} s")
    ax.axhline(W, color="0.6", lw=0.6, ls="--", label="endwall x = W")
    ax.set(xlabel="t (s)", ylabel=r"$x_f$ (m)", title="(c) wedge front position",
           ylim=(0, 1.08 * W), xlim=(-0.05 * t[-1], t[-1]))  # the front lives at t > 0
    _legend_outside(ax, ncols=2)

    # (d) mean slope
    ax = axs[1, 1]
    ax.plot(t, fields["mean_slope"], "-", color="C3", lw=1.0, label=r"$\bar\alpha(t)$")
    if fit is not None:
        for key, ls, lab in (("a_1", ":", r"$\bar\alpha_1$"), ("a_w", "--", r"$\bar\alpha_w$"),
                             ("a_2", "-.", r"$\bar\alpha_2$")):
            v = fit.get(key, {}).get("value")
            if v is not None and math.isfinite(v):
                ax.axhline(v, color="0.3", ls=ls, lw=0.8, label=f"{lab} = {v:.2f}°")
    if np.isfinite(tw):
        ax.axvline(tw, color="0.6", lw=0.6, label=f"front at wall, t = {tw:.2f} s")
    ax.set(xlabel="t (s)", ylabel=r"$\bar\alpha$ (deg)", title="(d) mean surface angle")
    _legend_outside(ax, ncols=2)
    return fig


def figure_transition(fields, fit: dict | None = None, model=None, times=None,
                      max_points: int = 20000, seed: int = 0):
    """Fig. 3-style panels: measured (symbols) against ``model`` (lines, optional)."""
    from ..analysis.fits import flux_slope_points, mean_slopes

    plt = _plt()
    W = float(fields.attrs["width"])
    q1, q2 = float(fields.attrs["q1"]), float(fields.attrs["q2"])
    from ..analysis.fits import transition_rates

    r1, r2 = transition_rates(fields)
    dq = r2 - r1
    tw = _t_wall(fields, fit)
    times = profile_times(fields, tw) if times is None else list(times)
    if fit is not None and fit.get("a_1", {}).get("value") is not None:
        a1, aw = fit["a_1"]["value"], fit["a_w"]["value"]
    else:
        ms = mean_slopes(fields)
        a1, aw = ms["a_1"], ms["a_w"]
    hscale = W * (math.tan(math.radians(aw)) - math.tan(math.radians(a1))) \
        if aw is not None and np.isfinite(aw) else float("nan")
    if not np.isfinite(hscale) or hscale == 0:
        hscale, hlabel = 1e-3, r"$\tilde h$ (mm)"
    else:
        hlabel = r"$\tilde h\,/\,[W(\tan\bar\alpha_w - \tan\bar\alpha_1)]$"
    fig, axs = plt.subplots(2, 2, figsize=(12, 10), constrained_layout=True)
    src = "measured" if model is None else "measured (symbols) vs model (lines)"
    fig.suptitle(f"Transition q1 = {q1 * 1e4:.3g} -> q2 = {q2 * 1e4:.3g} cm$^2$/s, "
                 f"W = {W:.3g} m: {src}")
    x = fields["x"].values
    for ax, var, scale, ylab, title in (
        (axs[0, 0], "q_dev", dq, r"$\tilde q\,/\,\tilde q_2$", "(a) flux deviation"),
        (axs[0, 1], "h_dev", hscale, hlabel, "(b) surface deviation"),
    ):
        curves = []
        for c, ti in zip(_colors(len(times)), times, strict=True):
            if var in fields:
                y = (_sel(fields, var, ti) / scale).values
                curves.append(y)
                ax.plot(x, y, "o", ms=3, mfc="none", color=c, label=_tlabel(ti))
            if model is not None and var in model:
                mt = model["t"].values
                if mt[0] - 1e-9 <= ti <= mt[-1] + 1e-9:
                    ym = (_sel(model, var, ti) / scale).values
                    if ym.shape == x.shape:
                        curves.append(ym)
                    ax.plot(model["x"], ym, "-", lw=1.2, color=c)
        if model is not None:
            ax.plot([], [], "-", color="0.3", label="model")
        _feed_line(ax, fields)
        ax.axhline(0, color="0.8", lw=0.6)
        ax.set(xlabel="x (m)", ylabel=ylab, title=title, xlim=(0, W))
        _ylim_beyond_feed_zone(ax, fields, curves)
        _legend_outside(ax)

    # (c) flux-slope scatter
    ax = axs[1, 0]
    s, q, _, _, xr_ = flux_slope_points(fields)
    rng = np.random.default_rng(seed)
    if s.size > max_points:
        pick = rng.choice(s.size, max_points, replace=False)
        s_p, q_p = s[pick], q[pick]
    else:
        s_p, q_p = s, q
    ax.plot(1e4 * q_p, -s_p, ".", ms=1.5, color="0.6", alpha=0.5,
            label=f"local points ({s.size})")
    if fit is not None and "flux_slope" in fit:
        qq = np.linspace(np.nanmin(q), np.nanmax(q), 50) if q.size else np.array([0, 1e-3])
        styles = {"deming": ("-", "C3"), "ols_q_on_slope": ("--", "C0"),
                  "ols_slope_on_q": (":", "C2")}
        labels = {"deming": "Deming", "ols_q_on_slope": "OLS q on dh/dx",
                  "ols_slope_on_q": "OLS dh/dx on q"}
        for name, m in fit["flux_slope"]["methods"].items():
            ls, col = styles.get(name, ("-", "k"))
            ax.plot(1e4 * qq, (qq - m["B"]) / m["A"], ls, color=col, lw=1.4,
                    label=f"{labels.get(name, name)}: A = {m['A']:.3g}, B = {m['B']:.3g} "
                          "m$^2$/s")
    ax.set(xlabel=r"q (cm$^2$/s)", ylabel=r"$\tan\alpha = -\partial h/\partial x$",
           title=f"(c) local slope vs local flux, {100 * xr_[0]:.3g} <= x <= "
                 f"{100 * xr_[1]:.3g} cm")
    _legend_outside(ax, ncols=1)

    # (d) mean slope, measured vs model
    ax = axs[1, 1]
    ax.plot(fields["t"], fields["mean_slope"], "-", color="C3", lw=1.2, label="measured")
    if model is not None and "mean_slope" in model:
        ax.plot(model["t"], model["mean_slope"], "--", color="C0", lw=1.2, label="model")
    ax.set(xlabel="t (s)", ylabel=r"$\bar\alpha$ (deg)", title="(d) mean surface angle")
    _legend_outside(ax)
    return fig


def make_figures(fields, outdir: str | Path, fit: dict | None = None, model=None,
                 formats=("png", "pdf")) -> list[Path]:
    """Write ``wedge.{png,pdf}``, (when the fields have a flux) ``transition.{png,pdf}`` and
    (CG fields with the contact stress) ``mu_of_i.{png,pdf}`` into ``outdir``; returns
    the paths."""
    plt = _plt()
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    if fit is None:
        from ..analysis.fits import fit_all

        fit = fit_all(fields)
    paths = []
    makers = [("wedge", lambda: figure_wedge(fields, fit))]
    if "flux" in fields and "q_dev" in fields:  # surface-only fields: no Fig. 3 panels
        makers.append(("transition", lambda: figure_transition(fields, fit, model=model)))
    if "friction_coefficient" in fields:  # CG fields with the contact stress: mu(I)
        from ..analysis.rheology import flowing_layer_points
        from .rheology_figures import figure_mu_of_i

        pts = flowing_layer_points(fields)
        if pts.n >= 20:  # fewer: analyze's notes say why there is no mu(I)
            makers.append(("mu_of_i", lambda: figure_mu_of_i(fields, pts)))
    for name, make in makers:
        fig = make()
        paths += save_figure(fig, outdir / name, formats=formats)
        plt.close(fig)
    return paths
