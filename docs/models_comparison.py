"""The docs/models.md comparison figure: the three continuum models on the Fig. 3 case
(q1 = 11 -> q2 = 35 cm^2/s, W = 0.69 m, alpha_1 = 27.9 deg, alpha_w = 29.7 deg,
A = 0.028 m^2/s, B = -0.015 m^2/s); mean slopes (deg) printed on stdout.

    python docs/models_comparison.py [OUT.png]      # default: docs/models_comparison.png
"""

from __future__ import annotations

import io
import sys

from heapflow.io.atomic import atomic_write_bytes
from heapflow.model import solve
from heapflow.report.model_figures import plot_variant_comparison

TIMES = [0.25, 0.75, 2.0, 3.8, 6.5, 9.8, 20.0]  # s
FIG3_CASE = dict(width=0.69, feed=(11e-4, 35e-4), alpha1=27.9, alpha_w=29.7, A=0.028,
                 B=-0.015, times=TIMES)


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    out = args[0] if args else "docs/models_comparison.png"
    dsets = {name: solve(name, **FIG3_CASE) for name in ("moving-front", "fickian",
                                                          "nonlinear")}
    fig = plot_variant_comparison(dsets)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    atomic_write_bytes(out, buf.getvalue())
    for name, ds in dsets.items():
        print(f"{name}: mean slope at t = {', '.join(f'{t:g}' for t in TIMES)} s: "
              + ", ".join(f"{v:.2f}" for v in ds.mean_slope.values))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
