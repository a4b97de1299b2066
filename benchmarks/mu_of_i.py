"""The mu(I) rheology of a heap run's flowing layer from its snapshots' contact forces
(issue 30): coarse-grains the snapshots of RUNDIR in a time range (Gauss kernel, w = d,
each snapshot its own frame), forms the stress, mu = tau/p and I
(:mod:`heapflow.analysis.rheology`), prints the flowing layer's mu in bins of I, the
share of the weight the contacts carry against depth, the fit of Jop et al.'s law, and
draws the figure (:func:`heapflow.report.rheology_figures.figure_mu_of_i`).

    nice -n 19 python benchmarks/mu_of_i.py /work/runs/paper_s1b --t-max 0 \\
        --title "paper case, q1" -o docs/paper_case_mu_of_i.png

A run that is still being written can be read from a copy of its run.h5 (``--copy``).
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rundir", type=Path)
    ap.add_argument("-o", "--output", type=Path, required=True, help="figure (.png)")
    ap.add_argument("--t-min", type=float, default=-np.inf, help="first snapshot time (s)")
    ap.add_argument("--t-max", type=float, default=np.inf, help="last snapshot time (s)")
    ap.add_argument("--title", default=None)
    ap.add_argument("--copy", action="store_true", help="read a copy of run.h5 (a run "
                    "in progress)")
    args = ap.parse_args()

    import matplotlib

    matplotlib.use("Agg")
    from heapflow.analysis.cg import analyze_run_cg
    from heapflow.analysis.rheology import fit_mu_of_i, flowing_layer_points
    from heapflow.report.figures import save_figure
    from heapflow.report.rheology_figures import binned, figure_mu_of_i

    rundir = args.rundir
    tmp = None
    if args.copy:
        tmp = Path(tempfile.mkdtemp(prefix="mu_of_i_"))
        for name in ("run.h5", "config.toml"):
            shutil.copy2(rundir / name, tmp / name)
        rundir = tmp
    t0 = time.perf_counter()
    ds = analyze_run_cg(rundir, "gauss", None, window=None)
    sel = (ds.t.values >= args.t_min) & (ds.t.values <= args.t_max)
    ds = ds.isel(t=np.flatnonzero(sel))
    print(f"coarse-grained {ds.sizes['t']} snapshots (t = {ds.t.values.min():.3g} .. "
          f"{ds.t.values.max():.3g} s) in {time.perf_counter() - t0:.0f} s")
    pts = flowing_layer_points(ds)
    fit = fit_mu_of_i(pts)
    print(f"flowing layer: {pts.n} node-times ({pts.selection})")
    print("   I range        n    mu median (quartiles)   depth median")
    edges = np.logspace(np.log10(pts.I.min()), np.log10(pts.I.max()), 11)
    for c, med, lo, hi, n in binned(pts.I, pts.mu, edges):
        k = (pts.I >= c / 1.3) & (pts.I <= c * 1.3)
        print(f"   I {c:8.4f}  {int(n):5d}    {med:.3f} ({lo:.3f}-{hi:.3f})"
              f"      {np.median(pts.depth[k]) * 1e3:5.1f} mm")
    share = pts.load_share[np.isfinite(pts.load_share)]
    print(f"sigma_zz / overburden: median {np.median(share):.3f} (quartiles "
          f"{np.percentile(share, 25):.3f}-{np.percentile(share, 75):.3f})")
    d = fit.as_dict()
    print(f"fit: mu_s {d['mu_s']:.4f} +- {d['errors']['mu_s']:.4f}, mu_2 {d['mu_2']:.3f} +- "
          f"{d['errors']['mu_2']:.3g}, I_0 {d['I_0']:.3g} +- {d['errors']['I_0']:.3g}, rms "
          f"{d['rms']:.3f}, constrained {d['constrained']}")
    fig = figure_mu_of_i(ds, pts, fit, title=args.title)
    for p in save_figure(fig, args.output.with_suffix(""), formats=("png",)):
        print(f"wrote {p}")
    if tmp is not None:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
