"""The stream's impact zone as heapflow finds it, beside the local-angle profile a person
reads it from, and the angles it moves (issue 30).

For each input (a fields .nc file, a run directory or a folder of LAMMPS dumps, analysed
with the defaults), prints the time-averaged local surface angle per 5 mm of the upstream
half (the profile the rule reads), the zone's end with the plateau and tolerance, and
alpha_1, alpha_w, alpha_2, A, B fitted from the zone's end to W against the same fits
from the feed-zone edge to W (no impact zone).

    nice -n 19 python benchmarks/impact_zone.py src/heapflow/data/heap_medium /tmp/chunk_fields/deck
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def fields_of(path: Path):
    from heapflow.analysis.pipeline import analyze_run
    from heapflow.io.netcdf import read_fields

    if path.suffix == ".nc":
        return read_fields(path)
    return analyze_run(path)


def report(path: Path) -> None:
    from heapflow.analysis.fitrange import impact_zone
    from heapflow.analysis.fits import fit_all
    from heapflow.errors import HeapflowError

    ds = fields_of(path)
    W, x0 = float(ds.attrs["width"]), float(ds.attrs.get("feed_zone_width", 0.0))
    zone = impact_zone(ds)
    print(f"\n== {path}: W = {W * 100:g} cm, feed zone {x0 * 100:g} cm, {ds.sizes['t']} "
          "windows")
    x, a = zone["x"], zone["angle"]
    up = (x > x0) & (x <= 0.5 * W)
    print("   x (cm)   local angle (deg), time-averaged")
    for xi, ai in zip(x[up], a[up], strict=True):
        mark = "  <- zone end" if abs(xi - zone["end"]) < 1e-9 else ""
        print(f"   {xi * 100:6.2f}   {ai:6.2f}{mark}")
    print(f"   plateau {zone['plateau']:.2f} deg, tolerance {zone['tolerance']:.2f} deg; end "
          f"{zone['end'] * 100:.2f} cm ({zone['rule']})")
    rows = []
    for label, rng in (("zone end .. W", None), ("feed zone .. W", (x0, W))):
        try:
            f = fit_all(ds, fit_range=rng)
        except HeapflowError as exc:  # e.g. Deming does not converge on the zone's points
            print(f"   {label}: {exc}; OLS (q on slope) instead")
            f = fit_all(ds, fit_range=rng, method="ols_q_on_slope")
            label += " (OLS)"
        rows.append((label, f["a_1"]["value"], f["a_w"]["value"], f["a_2"]["value"],
                     f["A"]["value"],
                     f["B"]["value"]))
    print("   fit range              alpha_1  alpha_w  alpha_2   A (m^2/s)  B (m^2/s)")
    for r in rows:
        print(f"   {r[0]:21s}  {r[1]:7.2f}  {r[2]:7.2f}  {r[3]:7.2f}   {r[4]:.4f}    "
              f"{r[5]:.4f}")
    d = np.subtract(rows[0][1:], rows[1][1:])
    print(f"   zone - no zone:         {d[0]:+7.2f}  {d[1]:+7.2f}  {d[2]:+7.2f}   {d[3]:+.4f}   "
          f"{d[4]:+.4f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("inputs", nargs="+", type=Path)
    for p in ap.parse_args().inputs:
        report(p)


if __name__ == "__main__":
    main()
