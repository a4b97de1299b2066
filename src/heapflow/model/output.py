"""Model output as an xarray Dataset with the field names of docs/contracts.md.

Coordinates ``x`` (bin centres, m) and ``t`` (the requested times, s); variables
``q_dev`` (q~, m^2/s, dims t, x), ``h_dev`` (bin means of h~, m, dims t, x), ``flux``
(q = q1 (1 - x/W) + q~, m^2/s), ``x_front`` (m, dim t) and ``mean_slope`` (degrees, dim t);
a finer time history ``t_history`` carries ``x_front_history`` and ``mean_slope_history``
for plots. Attributes: C, t_wall, the normalisation scales of Fig. 3, every input, and
the provenance (:mod:`heapflow.provenance`: ``provenance`` as JSON, ``heapflow_version``,
``git_commit``; :func:`heapflow.io.netcdf.write_fields` renews it on writing).
"""

from __future__ import annotations

import math

import numpy as np
import xarray as xr

from ..provenance import netcdf_attrs


def least_squares_slope(x: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Slope of the least-squares line through (x, h) along the last axis of ``h``."""
    xm = x - x.mean()
    return (h @ xm) / float(xm @ xm)


def mean_slope_deg(x, h_dev, tan_ref: float, x_min: float = 0.0) -> np.ndarray:
    """Mean surface angle a(t) (degrees): tan a = tan_ref - (least-squares slope of h~ over
    the bins with x >= ``x_min``). ``tan_ref`` is the slope of the initial surface."""
    sel = x >= x_min
    slope = least_squares_slope(x[sel], np.asarray(h_dev)[..., sel])
    return np.degrees(np.arctan(tan_ref - slope))


def front_from_profile(x, h_dev, threshold: float, width: float) -> np.ndarray:
    """The measured-style front (m): the first x where |h~| drops below ``threshold`` (m),
    interpolated linearly between bin centres (the paper's "h~ larger than d/2"); W if
    |h~| exceeds it everywhere, 0 if nowhere."""
    a = np.abs(np.atleast_2d(h_dev))
    out = np.empty(a.shape[0])
    for j, row in enumerate(a):
        below = np.nonzero(row < threshold)[0]
        if below.size == 0:
            out[j] = width
        elif below[0] == 0:
            out[j] = 0.0
        else:
            i = below[0]
            f = (row[i - 1] - threshold) / (row[i - 1] - row[i])
            out[j] = x[i - 1] + f * (x[i] - x[i - 1])
    return out


def build_dataset(
    *,
    x: np.ndarray,
    times: np.ndarray,
    q_dev: np.ndarray,
    h_dev: np.ndarray,
    q1: float,
    width: float,
    tan_ref: float,
    x_front: np.ndarray | None,
    history_t: np.ndarray,
    history_h: np.ndarray,
    history_x_front: np.ndarray | None,
    front_threshold: float,
    slope_x_min: float,
    attrs: dict,
):
    """Assemble the Dataset (see the module docstring). Arrays in SI units."""
    if x_front is None:
        x_front = front_from_profile(x, h_dev, front_threshold, width)
        history_x_front = front_from_profile(x, history_h, front_threshold, width)
    slope = mean_slope_deg(x, h_dev, tan_ref, slope_x_min)
    slope_hist = mean_slope_deg(x, history_h, tan_ref, slope_x_min)
    base = q1 * (1.0 - x / width)
    ds = xr.Dataset(
        data_vars={
            "q_dev": (("t", "x"), q_dev, {
                "units": "m^2/s", "long_name": "flux deviation q~ = q - q1 (1 - x/W)"}),
            "h_dev": (("t", "x"), h_dev, {
                "units": "m",
                "long_name": "surface deviation h~ = h(x,t) - h(x,0) - v_r1 t (bin mean)"}),
            "flux": (("t", "x"), base[None, :] + q_dev, {
                "units": "m^2/s", "long_name": "flux per unit gap q"}),
            "x_front": (("t",), np.asarray(x_front, float), {
                "units": "m", "long_name": "wedge front position x_f"}),
            "mean_slope": (("t",), slope, {
                "units": "degree", "long_name": "mean surface angle (least-squares line)"}),
            "x_front_history": (("t_history",), np.asarray(history_x_front, float), {
                "units": "m", "long_name": "wedge front position x_f on the solver history"}),
            "mean_slope_history": (("t_history",), slope_hist, {
                "units": "degree", "long_name": "mean surface angle on the solver history"}),
        },
        coords={
            "x": ("x", x, {"units": "m", "long_name": "distance from the left wall (bin centre)"}),
            "t": ("t", times, {"units": "s", "long_name": "time (feed change at t_step)"}),
            "t_history": ("t_history", history_t, {"units": "s"}),
        },
    )
    clean = {}
    for k, v in attrs.items():
        if v is None:
            continue
        if isinstance(v, bool):
            v = int(v)
        if isinstance(v, float) and not math.isfinite(v):
            v = float("nan")
        clean[k] = v
    ds.attrs.update(clean)
    ds.attrs.update({k: v for k, v in netcdf_attrs().items() if k != "history"})
    return ds
