"""Surface-only quantities of a transition, from a video's ``surface_height (t, x)``.

The same functions as for the DEM fields (:mod:`heapflow.analysis`), so that video and
particles are compared like with like:

* ``h_dev`` h~ = h(x, t) - h(x, 0) - v_r1 t, v_r1 = q1 / W;
* ``x_front`` x_f(t): scanning downstream from the feed zone, where |h~| first falls below
  d/2 (NaN before a wedge exists and for t <= 0, W once the front reached the endwall);
* ``slope`` dh/dx from a least-squares line over 5 cm; ``mean_slope`` alpha_bar (degrees)
  over feed_zone_width <= x <= W;
* the propagation constant C of Eq. 2 from x_f = sqrt(C t).
"""

from __future__ import annotations

import numpy as np

from ..analysis.fits import fit_front
from ..analysis.front import front_position
from ..analysis.surface import (
    REFERENCE_WINDOW,
    local_slope,
    mean_slope,
    reference_surface,
    surface_deviation,
)


def derive_surface_fields(ds, q1: float, width: float, diameter: float,
                          feed_zone_width: float = 0.0, q2: float | None = None,
                          slope_window: float = 0.05):
    """Add ``h_dev``, ``x_front``, ``slope`` and ``mean_slope`` to a Dataset with
    ``surface_height (t, x)``; ``q1``, ``q2`` in m^2/s, lengths in m. Returns a copy with
    the inputs as attributes (``width``, ``q1``, ``q2``, ``diameter``,
    ``feed_zone_width``)."""
    ds = ds.copy()
    h = ds["surface_height"].values
    t = ds["t"].values
    x = ds["x"].values
    # the reference state h(x, 0): the mean of the surfaces of the last REFERENCE_WINDOW
    # before the change, carried along the q1 rise (never interpolated towards a frame
    # after the change; the same choice as the particle and dump routes)
    h0, ref_idx = reference_surface(h, t, q1, width)
    hd = surface_deviation(h, t, q1, width, h0=h0)
    xf = front_position(hd, x, 0.5 * diameter, width, x_start=feed_zone_width)
    xf[t <= 0] = np.nan
    ds["h_dev"] = (("t", "x"), hd, {"units": "m",
                                    "long_name": "surface deviation h~ = h - h(x,0) - v_r1 t"})
    ds["x_front"] = (("t",), xf, {"units": "m", "long_name": "wedge front position x_f"})
    ds["slope"] = (("t", "x"), local_slope(h, x, window=slope_window),
                   {"units": "1", "long_name": "local slope dh/dx"})
    ds["mean_slope"] = (("t",), mean_slope(h, x, x_min=feed_zone_width, x_max=width),
                        {"units": "degree", "long_name": "mean surface angle alpha_bar"})
    ds.attrs.update(width=float(width), q1=float(q1), diameter=float(diameter),
                    feed_zone_width=float(feed_zone_width), front_threshold=0.5 * diameter,
                    slope_window=float(slope_window), reference_window=REFERENCE_WINDOW,
                    reference_frames=int(ref_idx.size),
                    reference_t=f"{float(t[ref_idx].min()):.4g}..{float(t[ref_idx].max()):.4g} s")
    if q2 is not None:
        ds.attrs["q2"] = float(q2)
    return ds


def propagation_constant(ds, confidence: float = 0.95) -> dict:
    """C (m^2/s) with its confidence interval from the fronts of ``ds`` (Eq. 2)."""
    f = fit_front(ds["t"].values, ds["x_front"].values, float(ds.attrs["width"]),
                  confidence=confidence)
    return f["C"]
