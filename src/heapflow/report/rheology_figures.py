"""The mu(I) figure of the flowing layer (:mod:`heapflow.analysis.rheology`).

:func:`figure_mu_of_i`: (a) mu against I for the flowing layer's nodes (points coloured by
depth below the surface), the medians and quartiles in bins of log I, the fitted
mu(I) = mu_s + (mu_2 - mu_s) / (1 + I_0 / I) and Jop et al.'s glass-bead law for
reference; (b) sigma_zz over the overburden g int rho dz against depth below the surface:
the share of the weight above that the contacts carry (the side walls hold the rest).
"""

from __future__ import annotations

import numpy as np

from ..analysis.rheology import (
    JOP_GLASS,
    MuOfIFit,
    RheologyPoints,
    fit_mu_of_i,
    flowing_layer_points,
    mu_of_i,
)


def binned(I, mu, edges):  # noqa: E741
    """(centres, median, lower quartile, upper quartile, count) of mu in bins of I."""
    k = np.digitize(I, edges)
    rows = []
    for i in range(1, len(edges)):
        m = k == i
        if m.sum() >= 5:
            q = np.percentile(mu[m], [25, 50, 75])
            rows.append((np.sqrt(edges[i - 1] * edges[i]), q[1], q[0], q[2], int(m.sum())))
    return np.array(rows).reshape(-1, 5)


def figure_mu_of_i(ds, points: RheologyPoints | None = None, fit: MuOfIFit | None = None,
                   title: str | None = None):
    """The figure of the module docstring from a CG fields Dataset with the stress."""
    import matplotlib.pyplot as plt

    pts = points or flowing_layer_points(ds)
    if fit is None:
        fit = fit_mu_of_i(pts)
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4.4), constrained_layout=True)
    sc = ax.scatter(pts.I, pts.mu, c=pts.depth * 1e3, s=4, alpha=0.35, cmap="viridis",
                    rasterized=True)
    fig.colorbar(sc, ax=ax, label="depth below the surface (mm)")
    lo, hi = float(np.min(pts.I)), float(np.max(pts.I))
    edges = np.logspace(np.log10(lo), np.log10(hi), 13)
    b = binned(pts.I, pts.mu, edges)
    if b.size:
        ax.errorbar(b[:, 0], b[:, 1], yerr=[b[:, 1] - b[:, 2], b[:, 3] - b[:, 1]], fmt="o",
                    color="k", ms=4, capsize=2, label="median, quartiles")
    ii = np.logspace(np.log10(lo), np.log10(hi), 100)
    e = fit.errors
    ax.plot(ii, fit(ii), "r-", lw=1.8,
            label=(f"fit: mu_s {fit.mu_s:.3f}±{e['mu_s']:.3f}, mu_2 {fit.mu_2:.2f}"
                   f"±{e['mu_2']:.2g}, I_0 {fit.I_0:.3g}±{e['I_0']:.2g}"
                   + ("" if fit.constrained else
                      f"\n(mu_2, I_0 not pinned down by I <= {hi:.2g})")))
    ax.plot(ii, mu_of_i(ii, *JOP_GLASS.values()), "b--", lw=1.2,
            label="Jop et al. 2006 (glass, no side walls)")
    ax.set_xscale("log")
    ax.set_xlabel("inertial number I")
    ax.set_ylabel("mu = tau / p")
    ax.set_ylim(0.0, max(0.9, float(np.percentile(pts.mu, 99)) * 1.05))
    ax.legend(fontsize=7.5, loc="upper left")
    ax.set_title(f"(a) flowing layer: {pts.n} node-times", fontsize=9)
    # (b) the share of the weight above that the contacts carry, against depth
    share = pts.load_share
    ok = np.isfinite(share)
    bx.scatter(pts.depth[ok] * 1e3, share[ok], s=3, alpha=0.25, color="0.4",
               rasterized=True, label="sigma_zz / g int rho dz at the nodes")
    dmax = float(np.max(pts.depth))
    db = binned(pts.depth[ok], share[ok], np.linspace(float(np.min(pts.depth)), dmax, 10))
    if db.size:
        bx.errorbar(db[:, 0] * 1e3, db[:, 1], yerr=[db[:, 1] - db[:, 2], db[:, 3] - db[:, 1]],
                    fmt="ko-", ms=4, capsize=2, label="median, quartiles")
    bx.axhline(1.0, color="r", ls="--", lw=1.2, label="all the weight (no wall support)")
    bx.set_ylim(0.0, 2.0)
    bx.set_xlabel("depth below the surface (mm)")
    bx.set_ylabel("sigma_zz / overburden")
    bx.legend(fontsize=7.5, loc="upper right")
    bx.set_title("(b) sigma_zz over the weight above (below 1: the side walls hold the rest)",
                 fontsize=9)
    fig.suptitle(title or f"mu(I) of the flowing layer ({pts.selection})", fontsize=9)
    return fig
