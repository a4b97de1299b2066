"""The x range of the angle and flux-slope fits: the end of the stream's impact zone,
found from the heap's own local-angle profile (:func:`impact_zone`), and the fields'
mean slope over that range (:func:`apply_fit_range`). Used by both the fields
(:mod:`heapflow.analysis.fields`) and the fits (:mod:`heapflow.analysis.fits`), which
therefore do not import each other."""

from __future__ import annotations

import numpy as np

from ..errors import HeapflowError
from .surface import mean_slope


def time_mask(t, t_min: float | None, t_max: float | None) -> np.ndarray:
    """t_min <= t <= t_max (either bound may be None)."""
    sel = np.ones(np.shape(t), bool)
    if t_min is not None:
        sel &= t >= t_min
    if t_max is not None:
        sel &= t <= t_max
    return sel


#: The impact zone's end: the local angle must come within this many robust standard
#: deviations of the downstream plateau (and at least IMPACT_ZONE_MIN_TOLERANCE deg).
IMPACT_ZONE_SIGMAS = 3.0
IMPACT_ZONE_MIN_TOLERANCE = 1.0


def local_angle_profile(fields, t_min: float | None = None,
                        t_max: float | None = None) -> np.ndarray:
    """The time-averaged local surface angle (deg) per x bin: arctan of the mean of
    -dh/dx over the frames in [t_min, t_max] (NaN where no frame has a slope)."""
    tan = -fields["slope"].values[time_mask(fields["t"].values, t_min, t_max)]
    with np.errstate(all="ignore"):
        mean = np.nanmean(tan, axis=0) if tan.size else np.full(fields.sizes["x"], np.nan)
    return np.degrees(np.arctan(mean))


def impact_zone(fields, t_min: float | None = None, t_max: float | None = None) -> dict:
    """Where the stream's impact zone ends, from the heap's own local-angle profile.

    The falling stream lands just beyond the feed zone and brakes there: the surface is
    flatter than the heap's (the flow is not yet depositing by the local flux-slope
    relation). Downstream the time-averaged local angle sits on a plateau: its median
    over the downstream half, with a robust spread (1.4826 x the median absolute
    deviation about its linear trend along x). The zone ends at the first bin beyond the
    feed zone from which the angle stays within ``IMPACT_ZONE_SIGMAS`` spreads (at least
    ``IMPACT_ZONE_MIN_TOLERANCE`` deg) of the plateau or above it all the way to
    mid-heap: noise downstream does not move it, and a non-monotone profile inside the
    zone (a bump, a dip) does not end it early. A heap that follows the relation
    everywhere (steepest at the feed-zone edge) has no zone: the first bin. Returns
    {"end" (m), "plateau", "tolerance" (deg), "x" (m), "angle" (deg): the profile that
    decided it, "rule"}."""
    x = fields["x"].values
    W = float(fields.attrs["width"])
    x0 = float(fields.attrs.get("feed_zone_width", 0.0))
    angle = local_angle_profile(fields, t_min, t_max)
    out = {"x": x, "angle": angle, "plateau": float("nan"), "tolerance": float("nan"),
           "end": x0, "rule": "no slope beyond the feed zone: the feed-zone edge"}
    ok = np.isfinite(angle) & (x > x0)
    down = ok & (x > 0.5 * W)
    up = np.flatnonzero(ok & (x <= 0.5 * W))
    if not down.any() or up.size == 0:
        return out
    plateau = float(np.median(angle[down]))
    # the noise about the plateau's own trend (a heap's angle drifts slowly along x)
    resid = angle[down] - np.polyval(np.polyfit(x[down], angle[down], 1), x[down]) \
        if np.count_nonzero(down) >= 3 else angle[down] - plateau
    spread = 1.4826 * float(np.median(np.abs(resid - np.median(resid))))
    tol = max(IMPACT_ZONE_MIN_TOLERANCE, IMPACT_ZONE_SIGMAS * spread)
    on = angle[up] >= plateau - tol
    # the first upstream bin from which every bin to mid-heap is on the plateau
    below = np.flatnonzero(~on)
    first = 0 if below.size == 0 else below[-1] + 1
    if first >= up.size:
        end, rule = 0.5 * W, "the upstream half never reaches the plateau: mid-heap"
    else:
        end = float(x[up[first]])
        rule = (f"first x beyond the feed zone from which the time-averaged local angle "
                f"stays >= {plateau:.2f} - {tol:.2f} deg (the downstream half's median, "
                f"minus max({IMPACT_ZONE_MIN_TOLERANCE:g} deg, "
                f"{IMPACT_ZONE_SIGMAS:g} x its robust spread)) to mid-heap")
    out.update(plateau=plateau, tolerance=tol, end=end, rule=rule)
    return out


def impact_zone_end(fields, t_min: float | None = None, t_max: float | None = None) -> float:
    """x (m) where the stream's impact zone ends (:func:`impact_zone`)."""
    return float(impact_zone(fields, t_min, t_max)["end"])


def apply_fit_range(ds, fit_range: tuple[float, float] | None = None):
    """Set the x range of the angle fits and (re)compute ``mean_slope`` over it, in place:
    ``fit_range`` (m, m) when given, else from the end of the stream's impact zone
    (:func:`heapflow.analysis.fits.impact_zone`, where the time-averaged local angle
    reaches the downstream plateau) to W. The impact zone is where the falling stream
    lands and brakes: its surface is flatter than the heap's and would bias every mean
    angle low. Attributes:
    ``impact_zone_end``, ``fit_x_min``, ``fit_x_max`` (m), ``fit_range_source``,
    ``mean_slope_range``, ``impact_zone_plateau``, ``impact_zone_tolerance`` (deg),
    ``impact_zone_rule``; the variable ``local_angle_mean`` (x) is the profile that
    decided the zone. Returns ``ds``."""
    W = float(ds.attrs["width"])
    if "surface_height_fine" in ds:
        hf, xs = ds["surface_height_fine"].values, ds["x_surface"].values
    else:
        hf, xs = ds["surface_height"].values, ds["x"].values
    if "slope" in ds:
        zone = impact_zone(ds)
        xi = float(zone["end"])
        ds["local_angle_mean"] = (("x",), zone["angle"], {
            "units": "degree", "long_name": "time-averaged local surface angle (the "
            "profile that decides the impact zone)"})
        ds.attrs.update(impact_zone_plateau=zone["plateau"],
                        impact_zone_tolerance=zone["tolerance"], impact_zone_rule=zone["rule"])
    else:
        xi = float(ds.attrs.get("feed_zone_width", 0))
    if fit_range is None:
        lo, hi = xi, W
        how = ("from the data: the end of the stream's impact zone (where the local angle "
               "reaches the downstream plateau) to W")
    else:
        lo, hi = (float(v) for v in fit_range)
        if not (0 <= lo < hi) or np.count_nonzero((xs >= lo) & (xs <= hi)) < 2:
            raise HeapflowError(f"--fit-range: {lo:g}..{hi:g} m holds fewer than two surface "
                                f"columns of 0..{W:g} m")
        how = "given (--fit-range)"
    ds["mean_slope"] = (("t",), mean_slope(hf, xs, x_min=lo - 1e-9, x_max=hi + 1e-9),
                        {"units": "degree", "long_name": "mean surface angle alpha_bar"})
    ds.attrs.update(impact_zone_end=float(xi), fit_x_min=float(lo), fit_x_max=float(hi),
                    fit_range_source=how, mean_slope_range=f"{lo:g} m <= x <= {hi:g} m")
    return ds
