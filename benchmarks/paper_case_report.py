"""The paper case beside the paper (issue 26): analyse a run (or read its fields file), fit
it, solve the moving-front model with the fitted A, B and the measured angles, and print

* the table of fitted values beside the paper's (alpha_1, alpha_w, alpha_2, A and B by
  every regression, C measured and from Eq. 2, the front exponent, t_wall, the flux-slope
  point count and correlation);
* the q~/q~2 and h~ / (W (tan alpha_w - tan alpha_1)) profiles' RMS against the model at
  the paper's Fig. 3 times (0.25, 0.75, 2.0, 3.8, 6.5, 9.8 s, the nearest window; the
  times past the record are said), and alpha_bar(t) against the model;

and draw the wedge and transition figures at the paper's times into OUT/figures.

    nice -n 19 python benchmarks/paper_case_report.py /work/runs/paper_s1b -o /tmp/paper_report
    nice -n 19 python benchmarks/paper_case_report.py src/heapflow/data/heap_paper -o /tmp/pr
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

PAPER_TIMES = (0.25, 0.75, 2.0, 3.8, 6.5, 9.8)


def profile_rms(fields, model, t_paper, fit) -> list[tuple]:
    """(t asked, t of the window, rms q~/q~2, rms h~ scaled, n x) at each paper time."""
    from heapflow.analysis.fits import transition_rates

    r1, r2 = transition_rates(fields)
    W = float(fields.attrs["width"])
    a1, aw = fit["a_1"]["value"], fit["a_w"]["value"]
    h_scale = W * (math.tan(math.radians(aw)) - math.tan(math.radians(a1)))
    t = fields["t"].values
    rows = []
    for tp in t_paper:
        if tp > t.max() + 0.05:
            rows.append((tp, float("nan"), float("nan"), float("nan"), 0))
            continue
        i = int(np.argmin(np.abs(t - tp)))
        meas_q = fields["q_dev"].isel(t=i) / (r2 - r1)
        meas_h = fields["h_dev"].isel(t=i) / h_scale
        pq = model["q_dev"].interp(t=t[i], x=meas_q["x"]) / (r2 - r1)
        ph = model["h_dev"].interp(t=t[i], x=meas_h["x"]) / h_scale
        dq, dh = (meas_q - pq).values, (meas_h - ph).values
        ok = np.isfinite(dq) & np.isfinite(dh)
        rows.append((tp, float(t[i]), float(np.sqrt(np.mean(dq[ok] ** 2))),
                     float(np.sqrt(np.mean(dh[ok] ** 2))), int(ok.sum())))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("source", type=Path, help="run directory, shipped folder or fields .nc")
    ap.add_argument("-o", "--out", type=Path, required=True)
    ap.add_argument("--alpha-w", type=float, default=None, help="alpha_w (deg) for the "
                    "model when the record ends before the front reaches the endwall "
                    "(a partial run; said in the output)")
    args = ap.parse_args()
    import matplotlib

    matplotlib.use("Agg")
    from heapflow.analysis.fits import PAPER, compare_with_model, fit_all, predict_model
    from heapflow.analysis.pipeline import analyze_run
    from heapflow.io.netcdf import read_fields, write_fields
    from heapflow.report.figures import figure_transition, figure_wedge, save_figure
    from heapflow.report.tables import fit_json, fit_table

    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    if args.source.suffix == ".nc":
        fields = read_fields(args.source)
    else:
        fields = analyze_run(args.source)
        write_fields(fields, out / "fields.nc")
    fit = fit_all(fields)
    if not math.isfinite(fit["a_w"].get("value") or math.nan) and args.alpha_w is not None:
        print(f"note: the front has not reached the endwall in this record; the model "
              f"takes alpha_w = {args.alpha_w} deg (--alpha-w), not a measurement")
        fit["a_w"]["value"] = args.alpha_w
    model = predict_model(fields, fit)
    fit["model_rms"] = compare_with_model(fields, model)
    (out / "fit.json").write_text(json.dumps(fit_json(fit), indent=1, default=float))
    print(fit_table(fit))
    fs = fit["flux_slope"]
    print(f"\nflux-slope points: {fs['n']} from this run (the paper pools ~85 000 over its "
          f"runs), r = {fs['r']:.3f}")
    for name, m in fs["methods"].items():
        print(f"   {name:16s} A = {m['A']:.4f} [{m['A_ci'][0]:.4f}, {m['A_ci'][1]:.4f}]  "
              f"B = {m['B']:.4f} [{m['B_ci'][0]:.4f}, {m['B_ci'][1]:.4f}] m^2/s")
    print(f"   paper: A = {PAPER['A']}, B = {PAPER['B']} m^2/s")
    print("\nprofiles against the moving-front model (fitted A, B; measured angles):")
    print("   t (paper)  window t   rms q~/q~2   rms h~/(W dtan)   x points")
    for tp, tw, rq, rh, n in profile_rms(fields, model, PAPER_TIMES, fit):
        if n == 0:
            print(f"   {tp:6.2f} s   past the record")
            continue
        print(f"   {tp:6.2f} s   {tw:6.3f} s   {rq:8.4f}     {rh:8.4f}          {n}")
    mr = fit["model_rms"]
    print(f"   whole record: rms q~ {mr.get('q_dev', float('nan')):.3g} m^2/s, h~ "
          f"{mr.get('h_dev', float('nan')) * 1e3:.3g} mm, alpha_bar "
          f"{mr.get('mean_slope', float('nan')):.3g} deg")
    figs = out / "figures"
    figs.mkdir(exist_ok=True)
    import matplotlib.pyplot as plt

    t_max = float(fields["t"].values.max())
    times = [0.0, *[t for t in PAPER_TIMES if t <= t_max + 0.05]]
    for name, fig in (("wedge", figure_wedge(fields, fit)),
                      ("transition", figure_transition(fields, fit, model=model,
                                                       times=times))):
        for p in save_figure(fig, figs / name, formats=("png",)):
            print(f"wrote {p}")
        plt.close(fig)


if __name__ == "__main__":
    main()
