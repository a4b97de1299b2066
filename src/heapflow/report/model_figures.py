"""Fig. 3-style figure of a model run (and, optionally, measured fields on top).

Panels: (a) q~ / q~2 against x at the output times, (b) h~ / (W (tan alpha_w - tan alpha_1))
against x, (c) the front position x_f(t), (d) the mean surface angle a(t). Measured and
modelled Datasets share variable names (docs/contracts.md), so ``measured`` is drawn with
the same code, as circles.
"""

from __future__ import annotations

import io
import math

import numpy as np
from matplotlib.figure import Figure


def _scale(ds, key: str) -> tuple[float, bool]:
    v = float(ds.attrs.get(key, float("nan")))
    if math.isfinite(v) and v != 0.0:
        return v, True
    return 1.0, False


def plot_transition(ds, measured=None, title: str | None = None) -> Figure:
    """Draw the four panels for the model Dataset ``ds`` (from :func:`heapflow.model.solve`)
    and return the matplotlib Figure. ``measured``: an optional Dataset of measured fields
    with ``q_dev``, ``h_dev`` (dims t, x), ``x_front``, ``mean_slope`` (dim t)."""
    fig = Figure(figsize=(11.0, 8.0), layout="constrained")
    axs = fig.subplots(2, 2)
    ax_q, ax_h, ax_f, ax_a = axs[0, 0], axs[0, 1], axs[1, 0], axs[1, 1]
    qs, q_norm = _scale(ds, "q_dev_scale")
    hs, h_norm = _scale(ds, "h_dev_scale")
    width = float(ds.attrs.get("width", float(ds.x.max())))
    times = ds.t.values
    colours = [
        tuple(c) for c in __import__("matplotlib").colormaps["viridis"](
            np.linspace(0.0, 0.9, max(len(times), 2)))
    ]
    x = ds.x.values
    for i, t in enumerate(times):
        col = colours[i]
        ax_q.plot(x, ds.q_dev.values[i] / qs, color=col, label=f"t = {t:g} s")
        ax_h.plot(x, ds.h_dev.values[i] / hs, color=col, label=f"t = {t:g} s")
    if measured is not None:
        for i, t in enumerate(measured.t.values):
            col = colours[int(np.argmin(np.abs(times - t)))]
            if "q_dev" in measured:
                ax_q.plot(measured.x.values, measured.q_dev.values[i] / qs, "o", ms=3,
                          mfc="none", color=col)
            if "h_dev" in measured:
                ax_h.plot(measured.x.values, measured.h_dev.values[i] / hs, "o", ms=3,
                          mfc="none", color=col)
    fz = float(ds.attrs.get("feed_zone_width", 0.0))
    for ax in (ax_q, ax_h):
        if fz > 0:
            ax.axvline(fz, color="0.4", ls="--", lw=1, label="feed zone edge")
        ax.set_xlim(0, width)
        ax.set_xlabel("x (m)")
        ax.grid(alpha=0.3)
    ax_q.set_ylabel(r"$\tilde q / \tilde q_2$" if q_norm else r"$\tilde q$ (m$^2$/s)")
    ax_h.set_ylabel(
        r"$\tilde h \,/\, W(\tan\bar\alpha_w - \tan\bar\alpha_1)$" if h_norm
        else r"$\tilde h$ (m)"
    )
    ax_q.set_title(r"(a) flux deviation $\tilde q(x,t)$", loc="left", fontsize=10)
    ax_h.set_title(r"(b) surface deviation $\tilde h(x,t)$", loc="left", fontsize=10)
    ax_q.legend(fontsize=8, loc="best")
    ax_h.legend(fontsize=8, loc="best")

    th = ds.t_history.values
    ax_f.plot(th, ds.x_front_history.values, color="C0", label="model")
    ax_f.plot(times, ds.x_front.values, "s", color="C0", ms=5, label="output times")
    ax_f.axhline(width, color="0.4", ls=":", lw=1, label=f"endwall W = {width:g} m")
    t_wall = float(ds.attrs.get("t_wall", float("nan")))
    t_step = float(ds.attrs.get("t_step", 0.0))
    if math.isfinite(t_wall):
        tw = t_wall + (t_step if math.isfinite(t_step) else 0.0)
        ax_f.axvline(tw, color="C3", ls="--", lw=1, label=f"$t_w$ = {t_wall:.3g} s")
        ax_a.axvline(tw, color="C3", ls="--", lw=1, label=f"$t_w$ = {t_wall:.3g} s")
    if measured is not None and "x_front" in measured:
        ax_f.plot(measured.t.values, measured.x_front.values, "o", mfc="none", color="k",
                  label="measured")
    ax_f.set_xlabel("t (s)")
    ax_f.set_ylabel(r"front position $x_f$ (m)")
    ax_f.set_ylim(0, 1.08 * width)
    ax_f.set_title(r"(c) wedge front $x_f(t)$", loc="left", fontsize=10)
    ax_f.legend(fontsize=8, loc="best")
    ax_f.grid(alpha=0.3)

    ax_a.plot(th, ds.mean_slope_history.values, color="C0", label="model")
    ax_a.plot(times, ds.mean_slope.values, "s", color="C0", ms=5, label="output times")
    for key, sty, name in (("alpha1", ":", r"$\bar\alpha_1$"),
                           ("alpha_w", "-.", r"$\bar\alpha_w$")):
        if key in ds.attrs and math.isfinite(float(ds.attrs[key])):
            v = float(ds.attrs[key])
            ax_a.axhline(v, color="0.4", ls=sty, lw=1, label=f"{name} = {v:.3g}°")
    if measured is not None and "mean_slope" in measured:
        ax_a.plot(measured.t.values, measured.mean_slope.values, "o", mfc="none",
                  color="k", label="measured")
    ax_a.set_xlabel("t (s)")
    ax_a.set_ylabel(r"mean surface angle $\bar\alpha$ (°)")
    ax_a.set_title(r"(d) mean slope $\bar\alpha(t)$", loc="left", fontsize=10)
    ax_a.legend(fontsize=8, loc="best")
    ax_a.grid(alpha=0.3)

    if title is None:
        a = ds.attrs
        bits = [f"{a.get('variant', 'model')} model:",
                f"$q_1$ = {1e4 * float(a['q1']):.3g} → $q_2$ = {1e4 * float(a['q2']):.3g} "
                "cm$^2$/s,", f"W = {width:g} m"]
        if "A" in a:
            bits.append(f", A = {float(a['A']):.3g} m$^2$/s")
        if "C" in a and math.isfinite(float(a["C"])):
            bits.append(f", C = {float(a['C']):.3g} m$^2$/s")
        title = " ".join(bits).replace(" ,", ",")
    fig.suptitle(title, fontsize=11)
    return fig


def figure_png_bytes(ds, measured=None, dpi: int = 130) -> bytes:
    """The figure of :func:`plot_transition` as PNG bytes (to be written atomically),
    with the provenance in the PNG's metadata (as every heapflow figure)."""
    from ..provenance import figure_metadata, provenance

    fig = plot_transition(ds, measured)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, metadata=figure_metadata("png", provenance()))
    return buf.getvalue()


def plot_variant_comparison(datasets: dict, profile_times=(0.75, 2.0, 6.5)) -> Figure:
    """Compare model variants run on the same case: ``datasets`` maps a label to a Dataset
    (same grid and times). Panels: q~/q~2 and normalised h~ at ``profile_times``, x_f(t)
    and a(t). Uses the first Dataset's normalisation scales for all."""
    fig = Figure(figsize=(11.0, 8.0), layout="constrained")
    axs = fig.subplots(2, 2)
    ax_q, ax_h, ax_f, ax_a = axs[0, 0], axs[0, 1], axs[1, 0], axs[1, 1]
    first = next(iter(datasets.values()))
    qs, _ = _scale(first, "q_dev_scale")
    hs, _ = _scale(first, "h_dev_scale")
    styles = ["-", "--", ":", "-."]
    import matplotlib

    cmap = matplotlib.colormaps["viridis"]
    cols = [cmap(v) for v in np.linspace(0.0, 0.85, len(profile_times))]
    for k, (label, ds) in enumerate(datasets.items()):
        ls = styles[k % len(styles)]
        for j, t in enumerate(profile_times):
            i = int(np.argmin(np.abs(ds.t.values - t)))
            lab = f"{label}, t = {ds.t.values[i]:g} s"
            ax_q.plot(ds.x, ds.q_dev.values[i] / qs, ls, color=cols[j], label=lab)
            ax_h.plot(ds.x, ds.h_dev.values[i] / hs, ls, color=cols[j], label=lab)
        ax_f.plot(ds.t_history, ds.x_front_history, ls, color=f"C{k}", label=label)
        ax_a.plot(ds.t_history, ds.mean_slope_history, ls, color=f"C{k}", label=label)
    width = float(first.attrs["width"])
    for ax in (ax_q, ax_h):
        ax.set_xlim(0, width)
        ax.set_xlabel("x (m)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best", ncol=1)
    ax_q.set_ylabel(r"$\tilde q / \tilde q_2$")
    ax_h.set_ylabel(r"$\tilde h \,/\, W(\tan\bar\alpha_w - \tan\bar\alpha_1)$")
    ax_q.set_title("(a) flux deviation", loc="left", fontsize=10)
    ax_h.set_title("(b) surface deviation", loc="left", fontsize=10)
    ax_f.set_xlabel("t (s)")
    ax_f.set_ylabel(r"front position $x_f$ (m)")
    ax_f.set_title(r"(c) front ($x_f$ where $|\tilde h|$ < threshold if no imposed front)",
                   loc="left", fontsize=10)
    ax_f.legend(fontsize=8, loc="best")
    ax_f.grid(alpha=0.3)
    ax_a.set_xlabel("t (s)")
    ax_a.set_ylabel(r"mean surface angle $\bar\alpha$ (°)")
    ax_a.set_title(r"(d) mean slope $\bar\alpha(t)$", loc="left", fontsize=10)
    ax_a.legend(fontsize=8, loc="best")
    ax_a.grid(alpha=0.3)
    fig.suptitle("Continuum models compared on the Fig. 3 case "
                 r"($q_1$ = 11 → $q_2$ = 35 cm$^2$/s, W = 0.69 m, A = 0.028 m$^2$/s)",
                 fontsize=11)
    return fig
