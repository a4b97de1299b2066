"""The steady-state check before the change on a fields file (``heapflow steady
fields.nc``), for data from anywhere: the same check as a run's own
(:func:`heapflow.heap.steady.check_steady_state`: the surface beyond the feed zone rises
uniformly at v_r1 = q1/W), on the measured surface h(x, t) of the fields before t = 0.

The expected rise is the bulk rate the heap receives, q1_bulk / W (q1 phi_bar_nominal /
phi_bar, the rate h~ is taken against, :func:`heapflow.analysis.fields.derive_fields`),
when the fields record it, else the configured q1 / W. The record gives the rise velocity
of each third of the checked x range (upstream, middle, endwall).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import DataFileError, HeapflowError
from .surface import REFERENCE_WINDOW


def steady_from_fields(fields, window: float | None = None, tolerance: float = 0.1) -> dict:
    """The steady-state record of the fields ``fields`` (a Dataset or a netCDF path) over
    the last ``window`` s before t = 0 (default: the fields' ``reference_window``, else
    0.5 s), with ``tolerance``: the keys of
    :func:`heapflow.heap.steady.check_steady_state` (``v_segments``: per third) plus
    ``window``, ``tolerance``, ``rate_source`` and ``message``."""
    from ..heap.steady import check_steady_state

    if isinstance(fields, str | Path):
        from ..io.netcdf import read_fields

        fields = read_fields(Path(fields), required=("surface_height",))
    a = fields.attrs
    src = str(a.get("source") or "fields")
    if window is None:
        window = float(a.get("reference_window", REFERENCE_WINDOW))
    if window <= 0:
        raise HeapflowError(f"--window: must be positive, got {window} s")
    if not 0 < tolerance < 1:
        raise HeapflowError(f"--tolerance: must lie between 0 and 1, got {tolerance}")
    missing = [k for k in ("width", "q1") if k not in a]
    if missing:
        raise DataFileError(f"{src}: missing attribute(s) {', '.join(missing)}")
    if "surface_height_fine" in fields:
        h, xs = fields["surface_height_fine"].values, fields["x_surface"].values
    else:
        h, xs = fields["surface_height"].values, fields["x"].values
    t = fields["t"].values
    sel = (t <= 1e-12) & (t >= -window - 1e-12)
    if sel.sum() < 3:
        before = int((t <= 1e-12).sum())
        raise DataFileError(
            f"{src}: the check needs 3 frames within {window:g} s before t = 0, but "
            f"{int(sel.sum())} lie there ({before} before t = 0 in all"
            + (f", from t = {t[0]:.4g} s); --window {-t[0]:.3g} s takes in all of them)"
               if before >= 3 else ")"))
    if "q1_bulk" in a:
        q1, how = float(a["q1_bulk"]), "bulk rate q1 phi_bar_nominal/phi_bar"
    else:
        q1, how = float(a["q1"]), "configured q1"
    W = float(a["width"])
    rec = check_steady_state(t[sel], xs, h[sel], q1, W, float(a.get("feed_zone_width", 0.0)),
                             tolerance, n_segments=3)
    v = rec["v_segments"]
    thirds = ", ".join(f"{1e3 * x:.3g}" for x in v) if v else "n/a"
    msg = (f"steady-state check over the last {window:g} s before t = 0 ({int(sel.sum())} "
           f"frames): rise velocity {1e3 * rec['v_mean']:.3g} mm/s (q1/W = "
           f"{1e3 * rec['v_expected']:.3g} mm/s, {how}; error {rec['relative_error']:.1%}); "
           f"per third (upstream, middle, endwall): {thirds} mm/s: "
           f"{'ok' if rec['ok'] else 'NOT steady'}")
    return dict(rec, window=float(window), tolerance=float(tolerance), rate_source=how,
                message=msg, n_frames=int(sel.sum()),
                x_thirds=[[float(b[0]), float(b[-1])] for b in
                          np.array_split(np.asarray(rec["x_bins"]), 3) if b.size])
