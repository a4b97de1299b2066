"""Fields from particles and the measured-fields Dataset.

:class:`ParticleFields` bins particle frames (volumetric binning, :mod:`.binning`) into

* ``velocity_x`` u(x, z, t) and ``packing_fraction`` phi(x, z, t) on 10 mm x 2 mm bins,
* the surface height h(x, t) on 5 mm columns (finer 1 mm bins in z; definition in
  :mod:`.surface`),

averaging the frames that fall in the same time window (paper: 0.05 s).

:func:`build_fields` turns such raw fields (from particles or from the run's sampled
``/fields``) into the Dataset of docs/contracts.md, and :func:`derive_fields` computes the
derived variables (flux, slope, h_dev, q_dev, x_front, mean_slope) from the raw ones, so
that an ensemble average of raw fields can be re-derived.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from .base import AnalysisBase, require_increasing
from .binning import bin_edges, bin_volume, centres
from .fitrange import apply_fit_range  # noqa: F401  (public here too)
from .front import front_position
from .surface import (
    REFERENCE_MIN_FRAMES,
    REFERENCE_WINDOW,
    bulk_packing_fraction,
    flux,
    flux_deviation,
    heap_packing_fraction,
    local_slope,
    reference_surface,
    surface_deviation,
    surface_height,
)

#: Bin sizes of the paper's DEM analysis (m).
FLUX_BIN_X = 0.010
FLUX_BIN_Z = 0.002
SURFACE_BIN_X = 0.005
SURFACE_BIN_Z = 0.001
SLOPE_WINDOW = 0.05

#: The surface definitions h can follow (attribute ``surface_definition``).
SURFACE_DEFINITIONS = {
    "packing": "phi falls to phi_bulk/2 scanning down, interpolated",
    "optical": "projected area coverage of the particles' discs (union over the gap, as "
               "seen through the front wall) falls to 1/2 scanning down, per frame, "
               "averaged over the window",
}


@dataclass
class RunInfo:
    """The inputs a measurement needs (SI): W, T, nominal phi_bar, q1, q2 (m^2/s), feed
    zone width (m), particle diameter d (m), the time t_change (s) of the feed change, the
    delay feed_delay (s) until the change reaches the heap (half the ramp plus the fall
    from the insertion plane; 0 when unknown), and where they came from."""

    width: float
    gap: float
    q1: float
    q2: float
    phi_bar_nominal: float = 0.58
    feed_zone_width: float = 0.0
    diameter: float | None = None
    t_change: float = 0.0
    feed_delay: float = 0.0
    source: str = ""
    feed_delay_source: str = ""

    def attrs(self) -> dict:
        """netCDF attributes (an unknown d becomes the paper's DEM value, 2 mm, and says
        so in ``diameter_source``)."""
        d = asdict(self)
        d["source"] = str(d["source"])
        d["diameter_source"] = "given" if self.diameter is not None else "default (2 mm)"
        if self.diameter is None:
            d["diameter"] = 0.002
        return d


#: Particles falling faster than this (m/s, downwards) belong to the feed stream, not the
#: heap: the stream falls at the insertion speed (1 m/s) and faster (2 m/s after the
#: paper's 0.2 m drop), while the flowing layer's own vertical speed stays a few dm/s.
FALLING_SPEED = 0.5


def surface_particles(frame):
    """The rows of ``frame`` that can make the surface: all but those falling faster than
    :data:`FALLING_SPEED` (None: the frame has no vertical velocity, all of them). In a
    dump the feed's insertion slab and stream otherwise count as bed above the feed zone
    (phi 0.24-0.27 in 10 mm bins on a LAMMPS heap)."""
    vz = getattr(frame, "velocity_z", None)
    if vz is None:
        return None
    return np.asarray(vz) > -FALLING_SPEED


class ParticleFields(AnalysisBase):
    """u, phi on (x, z) bins and h on surface columns from particle frames.

    ``width`` W and ``gap`` T in m; ``window`` (s): frames whose times fall in the same
    window of this length (counted from ``t_origin``) are averaged into one sample, None
    keeps every frame. Results: ``t``, ``x``, ``z``, ``velocity_x``, ``packing_fraction``,
    ``x_surface``, ``z_surface``, ``surface_packing_fraction``, ``surface_height``,
    ``phi_bulk``, ``frames_per_window`` (frames averaged into each sample; frame times
    must increase); with ``optical=True`` also ``surface_height_optical`` (m, on the surface
    columns): the optical surface of :mod:`.optical` (projected coverage falls to 1/2) of
    every frame, averaged over the frames of each window (NaN frames skipped), on cells of
    ``optical_resolution`` (m).
    """

    def __init__(self, frames, width: float, gap: float, window: float | None = None,
                 t_origin: float = 0.0, bin_x: float = FLUX_BIN_X, bin_z: float = FLUX_BIN_Z,
                 surface_bin_x: float = SURFACE_BIN_X, surface_bin_z: float = SURFACE_BIN_Z,
                 progress: bool = False, optical: bool = False,
                 optical_resolution: float | None = None):
        super().__init__(frames, progress=progress)
        from .optical import OPTICAL_RESOLUTION

        self.optical = bool(optical)
        self.optical_resolution = float(optical_resolution or OPTICAL_RESOLUTION)
        self.width, self.gap = float(width), float(gap)
        self.window, self.t_origin = window, t_origin
        self.x_edges = bin_edges(0.0, width, bin_x)
        self.xs_edges = bin_edges(0.0, width, surface_bin_x)
        self.dz, self.dzs = bin_z, surface_bin_z

    def _prepare(self):
        self._samples = []  # (t_mean, vol, mom, vol_s) per window
        self._optical = []  # window-mean optical surface per window
        self._key = None
        self._acc = None
        self._counts = []  # frames per window
        self._last_t = -np.inf

    def _window_key(self, t):
        if self.window is None:
            return self.n_frames
        return int(np.floor((t - self.t_origin) / self.window + 1e-9))

    def _flush(self):
        if self._acc is not None:
            times, vol, mom, vols, hopt = self._acc
            n = len(times)
            self._samples.append((float(np.mean(times)), vol / n, mom / n, vols / n))
            self._counts.append(n)
            if self.optical:
                hs = np.asarray(hopt)
                cnt = np.isfinite(hs).sum(axis=0)
                with np.errstate(invalid="ignore", divide="ignore"):
                    self._optical.append(np.where(cnt > 0, np.nansum(hs, axis=0) / cnt,
                                                  np.nan))
        self._acc = None

    @staticmethod
    def _grow(a, nz):
        if a.shape[1] >= nz:
            return a
        return np.pad(a, ((0, 0), (0, nz - a.shape[1])))

    def _single_frame(self, frame):
        if not frame.time > self._last_t:
            require_increasing([self._last_t, frame.time], "particle frames")
        self._last_t = frame.time
        key = self._window_key(frame.time)
        if key != self._key:
            self._flush()
            self._key = key
        pos, r = frame.position, frame.radius
        ztop = float(np.max(pos[:, -1] + r)) if r.size else 0.0
        nz = max(1, int(np.ceil(ztop / self.dz)))
        nzs = max(1, int(np.ceil(ztop / self.dzs)))
        if self._acc is None:
            nx, nxs = self.x_edges.size - 1, self.xs_edges.size - 1
            self._acc = [[], np.zeros((nx, nz)), np.zeros((nx, nz)), np.zeros((nxs, nzs)),
                         []]
        acc = self._acc
        acc[1], acc[2] = self._grow(acc[1], nz), self._grow(acc[2], nz)
        acc[3] = self._grow(acc[3], nzs)
        ze = self.dz * np.arange(acc[1].shape[1] + 1)
        zse = self.dzs * np.arange(acc[3].shape[1] + 1)
        bin_volume(pos, r, frame.velocity_x, self.x_edges, ze, acc[1], acc[2])
        scratch = np.zeros_like(acc[3])
        bed = surface_particles(frame)
        if bed is None:
            bin_volume(pos, r, frame.velocity_x, self.xs_edges, zse, acc[3], scratch)
        else:
            bin_volume(pos[bed], r[bed], frame.velocity_x[bed], self.xs_edges, zse, acc[3],
                       scratch)
        acc[0].append(frame.time)
        if self.optical:
            from .optical import optical_surface_height

            acc[4].append(optical_surface_height(pos[:, 0], pos[:, -1], r, self.xs_edges,
                                                 self.optical_resolution))

    def _conclude(self):
        self._flush()
        s = self._samples
        nz = max(v.shape[1] for _, v, _, _ in s)
        nzs = max(v.shape[1] for _, _, _, v in s)
        vol = np.stack([self._grow(v, nz) for _, v, _, _ in s])
        mom = np.stack([self._grow(m, nz) for _, _, m, _ in s])
        vols = np.stack([self._grow(v, nzs) for _, _, _, v in s])
        x, xs = centres(self.x_edges), centres(self.xs_edges)
        z = self.dz * (np.arange(nz) + 0.5)
        zs = self.dzs * (np.arange(nzs) + 0.5)
        dxb = self.x_edges[1] - self.x_edges[0]
        dxs = self.xs_edges[1] - self.xs_edges[0]
        phi = vol / (dxb * self.dz * self.gap)
        with np.errstate(invalid="ignore", divide="ignore"):
            u = np.where(vol > 0, mom / vol, np.nan)
        phis = vols / (dxs * self.dzs * self.gap)
        phi_bulk = bulk_packing_fraction(phis)
        r = self.results
        r.t = np.array([t for t, *_ in s])
        r.frames_per_window = np.array(self._counts, dtype=np.int64)
        r.x, r.z, r.x_surface, r.z_surface = x, z, xs, zs
        r.velocity_x, r.packing_fraction = u, phi
        r.surface_packing_fraction = phis
        r.phi_bulk = phi_bulk
        r.surface_height = surface_height(phis, zs, phi_bulk)
        if self.optical:
            r.surface_height_optical = np.stack(self._optical)


def _units(ds):
    units = {
        "x": "m", "z": "m", "t": "s", "x_surface": "m", "surface_height": "m",
        "surface_height_fine": "m", "flux": "m^2/s", "velocity_x": "m/s",
        "packing_fraction": "1", "h_dev": "m", "q_dev": "m^2/s", "slope": "1",
        "x_front": "m", "mean_slope": "degree", "surface_height_packing": "m",
    }
    long = {
        "surface_height": "surface height h", "flux": "bulk volume flux per unit gap q",
        "velocity_x": "horizontal velocity u (volume-weighted bin average)",
        "packing_fraction": "gap-averaged solid packing fraction phi",
        "h_dev": "surface deviation h~ = h - h(x,0) - v_r1 t",
        "q_dev": "flux deviation q~ = q - q1 (1 - x/W)", "slope": "local slope dh/dx",
        "x_front": "wedge front position x_f", "mean_slope": "mean surface angle alpha_bar",
        "surface_height_fine": "surface height h on the 5 mm surface columns",
        "surface_height_packing": "packing-fraction surface (phi falls to phi_bulk/2) on "
                                  "the 5 mm surface columns",
    }
    for k, u in units.items():
        if k in ds.variables:
            ds[k].attrs["units"] = u
            if k in long:
                ds[k].attrs["long_name"] = long[k]
    return ds


def derive_fields(ds, phi_bar: float | str = "measured", slope_window: float = SLOPE_WINDOW,
                  front_threshold: float | None = None, front_x_start: float | None = None,
                  rates: str = "bulk", reference_window: float = REFERENCE_WINDOW,
                  reference_min_frames: int = REFERENCE_MIN_FRAMES,
                  fit_range: tuple[float, float] | None = None):
    """(Re)compute ``flux``, ``slope``, ``h_dev``, ``q_dev``, ``x_front``, ``mean_slope``
    from the raw fields of ``ds`` (``surface_height[_fine]``, ``velocity_x``,
    ``packing_fraction``) and the attributes ``width``, ``q1``, ``q2``, ``diameter``,
    ``feed_zone_width``, ``phi_bar_nominal``.

    ``phi_bar``: ``"measured"`` (mean phi of the bins below the surface, beyond the feed
    zone and above the first particle layer on the floor) or a number. ``rates``: the q1,
    q2 of h~ and q~. ``"bulk"``: the bulk rates the heap receives, q * phi_bar_nominal /
    phi_bar (the feeder inserts q T phi_bar_nominal of solid; a heap packed at phi_bar
    rises at that / (T phi_bar)), so that h~ and q~ vanish in the q1 steady state;
    ``"nominal"``: the configured q1, q2. Both are kept as attributes (``q1_bulk``,
    ``q2_bulk``, ``deviation_rates``). ``front_threshold`` defaults to d/2; the front scan
    starts at ``front_x_start``, by default the feed-zone edge (as for video surfaces,
    :mod:`heapflow.video.front`). Without ``surface_height_fine`` (surface-only fields on
    one x grid) ``surface_height`` serves.

    The reference state h(x, 0) of h~ is the mean of the surfaces of the last
    ``reference_window`` s before the change (at least ``reference_min_frames``
    frames), each carried forward along the q1 rise
    (:func:`heapflow.analysis.surface.reference_surface`); no frame after t = 0 enters it.
    ``mean_slope`` is fitted over ``fit_range`` (m, m) when given, else from the end of
    the stream's impact zone, found in the data
    (:func:`heapflow.analysis.fitrange.impact_zone`), to W; attributes
    ``impact_zone_end``, ``fit_x_min``, ``fit_x_max``, ``fit_range_source`` record it.
    A time axis that does not increase is an error. Returns a new Dataset."""
    from ..errors import HeapflowError

    if rates not in ("bulk", "nominal"):
        raise HeapflowError(f"rates: 'bulk' or 'nominal', got {rates!r}")
    ds = ds.copy()
    a = ds.attrs
    W, d = float(a["width"]), float(a["diameter"])
    x, t = ds["x"].values, ds["t"].values
    require_increasing(t, str(a.get("source") or "fields"))
    h = ds["surface_height"].values
    if "surface_height_fine" in ds:
        hf, xs = ds["surface_height_fine"].values, ds["x_surface"].values
    else:
        hf, xs = h, x
    x0 = float(a.get("feed_zone_width", 0.0))
    factor = 1.0
    if "velocity_x" in ds:
        phi = ds["packing_fraction"].values
        z = ds["z"].values
        if phi_bar == "measured":
            # bins below the packing-fraction surface, whichever surface h is
            hp = h
            if "surface_height_packing" in ds:
                hp = _interp_x(ds["surface_height_packing"].values, ds["x_surface"].values, x)
            pb = heap_packing_fraction(phi, z, hp, floor=d, x=x, x_min=x0)
            if not np.isfinite(pb):
                pb = float(a.get("phi_bar_nominal", 0.58))
        else:
            pb = float(phi_bar)
        ds.attrs["phi_bar"] = pb
        ds.attrs["phi_bar_method"] = "measured" if phi_bar == "measured" else "given"
        ds["flux"] = (("t", "x"), flux(ds["velocity_x"].values, phi, z, pb))
        if rates == "bulk":
            factor = float(a.get("phi_bar_nominal", pb)) / pb
    q1, q2 = float(a["q1"]) * factor, float(a["q2"]) * factor
    ds.attrs.update(q1_bulk=q1, q2_bulk=q2, deviation_rates=rates)
    slope_fine = local_slope(hf, xs, window=slope_window)
    ds["slope"] = (("t", "x"), _interp_x(slope_fine, xs, x))
    h0, ref = reference_surface(h, t, q1, W, window=reference_window,
                                min_frames=reference_min_frames)
    h0_fine, _ = reference_surface(hf, t, q1, W, window=reference_window,
                                   min_frames=reference_min_frames)
    ds["h_dev"] = (("t", "x"), surface_deviation(h, t, q1, W, h0=h0))
    ds.attrs.update(reference_window=float(reference_window), reference_frames=int(ref.size),
                    reference_t_first=float(t[ref[0]]), reference_t_last=float(t[ref[-1]]))
    if "flux" in ds:
        ds["q_dev"] = (("t", "x"), flux_deviation(ds["flux"].values, x, q1, W))
    thr = d / 2 if front_threshold is None else float(front_threshold)
    hd_fine = surface_deviation(hf, t, q1, W, h0=h0_fine)
    xstart = x0 if front_x_start is None else float(front_x_start)
    xf = front_position(hd_fine, xs, thr, W, x_start=xstart)
    xf[t <= 0] = np.nan
    ds["x_front"] = (("t",), xf)
    ds.attrs.update(front_threshold=thr, slope_window=slope_window, front_x_start=xstart)
    return _units(apply_fit_range(ds, fit_range))


def _interp_x(values, x_from, x_to):
    values = np.asarray(values, dtype=float)
    out = np.empty(values.shape[:-1] + (x_to.size,))
    flat_in = values.reshape(-1, values.shape[-1])
    flat_out = out.reshape(-1, x_to.size)
    for i, row in enumerate(flat_in):
        ok = np.isfinite(row)
        flat_out[i] = np.interp(x_to, x_from[ok], row[ok]) if ok.sum() >= 2 else np.nan
    return out


def build_fields(t, x, z, velocity_x, packing_fraction, x_surface, surface_height_fine,
                 info: RunInfo, phi_bar: float | str = "measured",
                 surface: str = "packing", surface_height_packing=None, **derive_kw):
    """The measured-fields Dataset (docs/contracts.md) from raw fields:

    ``t (nt)`` s, ``x (nx)``, ``z (nz)`` bin centres (m), ``velocity_x``,
    ``packing_fraction`` ``(nt, nx, nz)``, ``surface_height_fine (nt, nxs)`` on
    ``x_surface (nxs)``. ``surface_height (t, x)`` is the fine surface interpolated to the
    flux bins. Derived variables per :func:`derive_fields`.

    ``surface``: the definition of ``surface_height_fine``, ``"packing"`` (phi falls to
    phi_bulk/2, :mod:`.surface`) or ``"optical"`` (projected coverage falls to 1/2,
    :mod:`.optical`); with ``"optical"``, ``surface_height_packing (nt, nxs)`` (the packing
    surface) is kept beside it and sets the bins of the measured phi_bar.
    """
    import xarray as xr

    x, xs = np.asarray(x, float), np.asarray(x_surface, float)
    hf = np.asarray(surface_height_fine, float)
    h = _interp_x(hf, xs, x)
    if surface == "optical":  # no surface seen in the feed zone: missing, not extrapolated
        h[:, x < info.feed_zone_width] = np.nan
    ds = xr.Dataset(
        {
            "velocity_x": (("t", "x", "z"), np.asarray(velocity_x, float)),
            "packing_fraction": (("t", "x", "z"), np.asarray(packing_fraction, float)),
            "surface_height_fine": (("t", "x_surface"), hf),
            "surface_height": (("t", "x"), h),
        },
        coords={"t": np.asarray(t, float), "x": x, "z": np.asarray(z, float),
                "x_surface": xs},
        attrs={**info.attrs(), "kind": "measured", "n_runs": 1,
               "surface": surface, "surface_definition": SURFACE_DEFINITIONS[surface]},
    )
    if surface_height_packing is not None:
        ds["surface_height_packing"] = (("t", "x_surface"),
                                        np.asarray(surface_height_packing, float))
    return derive_fields(ds, phi_bar=phi_bar, **derive_kw)


def ensemble_average(datasets, **derive_kw):
    """Average raw fields of repeated runs (different seeds) on the first run's times
    (restricted to the common time range), then re-derive everything. ``velocity_x`` is
    averaged weighted by ``packing_fraction`` so that the flux of the average is the average
    flux."""
    import xarray as xr

    from ..errors import HeapflowError

    if not datasets:
        raise HeapflowError("ensemble average: no runs")
    if len(datasets) == 1:
        return datasets[0]
    ref = datasets[0]
    for i, ds in enumerate(datasets[1:], 1):
        if ds.sizes["x"] != ref.sizes["x"] or not np.allclose(ds.x, ref.x):
            raise HeapflowError(f"ensemble average: run {i} has different x bins")
        for k in ("width", "q1", "q2"):
            if not np.isclose(float(ds.attrs[k]), float(ref.attrs[k])):
                raise HeapflowError(f"ensemble average: run {i} has a different {k}")
    t0 = max(float(ds.t[0]) for ds in datasets)
    t1 = min(float(ds.t[-1]) for ds in datasets)
    t = ref.t.values[(ref.t.values >= t0 - 1e-9) & (ref.t.values <= t1 + 1e-9)]
    zmax = max(ds.sizes.get("z", 0) for ds in datasets)
    z = next(ds.z.values for ds in datasets if ds.sizes.get("z", 0) == zmax)
    parts = []
    keep = ["velocity_x", "packing_fraction", "surface_height", "surface_height_fine"]
    if all("surface_height_packing" in ds for ds in datasets):
        keep.append("surface_height_packing")
    for ds in datasets:
        d = ds[keep]
        d = d.reindex(z=z, fill_value=0.0)
        d["momentum"] = d.velocity_x.fillna(0.0) * d.packing_fraction
        parts.append(d.interp(t=t))
    stack = xr.concat(parts, dim="run")
    mean = stack.mean("run")
    with np.errstate(invalid="ignore", divide="ignore"):
        mean["velocity_x"] = (mean.momentum / mean.packing_fraction).where(
            mean.packing_fraction > 0)
    mean = mean.drop_vars("momentum")
    mean.attrs = dict(ref.attrs)
    mean.attrs["n_runs"] = len(datasets)
    mean.attrs["source"] = "; ".join(str(ds.attrs.get("source", "")) for ds in datasets)
    pb = derive_kw.pop("phi_bar", "measured")
    return derive_fields(mean, phi_bar=pb, **derive_kw)
