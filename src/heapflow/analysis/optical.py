"""The optical (projected) surface: what a camera sees through the glass front wall.

The paper's experiments find the free surface in images taken through the front wall: a
pixel shows a particle if *any* grain across the gap T covers it. The matching surface from
particles is the projection of the grains on the x-z plane, the union over the gap of their
discs (radius r, centre (x, z); the y coordinate is dropped):

* every 5 mm surface column is split into ``n_sub`` sub-columns (about 0.25 mm wide) and
  each sub-column into cells of ``dz`` (0.25 mm) in z; a cell is *covered* when its centre
  lies inside at least one disc (:func:`projected_cover`, numba, ``cache=True``);
* the **top** of a sub-column is, scanning down, the first covered cell with at least 60 %
  of the cells over the next 5.6 mm (``persistence``, about 3 d) covered, and its height
  the exact top of the discs over that sub-column (:func:`sub_column_tops`): a grain or a
  small cluster in flight, with background below it, is not the heap's surface;
* the **optical surface height** h_opt of a column is the height below which half of its
  width is covered by the visible heap: the median of its sub-columns' tops
  (:func:`optical_surface_height`; NaN when fewer than half of them have a top).

This is what the camera analysis measures (:mod:`heapflow.video.surface`: in every pixel
column the first background-to-particle transition from the top with 60 % of the next
8 px = 5.6 mm at 0.7 mm/px in the particles, then the median over the columns of a 5 mm
bin), computed from the particles without an image: no shading, blur, noise or pixels.
With ``persistence`` -> 0 it is the median height of the highest grain over each
sub-column. (:func:`coverage_profile` gives the plain projected coverage c(x, z), the
fraction of a column's width covered at height z, for plots and checks.)

In the feed zone the falling feed stream covers the view up to the feeder (the camera's
region of interest leaves it out for the same reason): :func:`mask_feed_zone` marks the
columns lying wholly inside it missing (NaN) rather than report the top of the stream.

Lengths in m throughout. The per-frame heights are averaged over the frames of a time
window by :class:`heapflow.analysis.fields.ParticleFields` (``optical=True``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: Default size of the coverage cells (m): sub-column width and cell height.
OPTICAL_RESOLUTION = 0.25e-3
#: Default persistence depth (m) below a sub-column's top: 8 px at 0.7 mm/px, the video
#: finder's run length (:mod:`heapflow.video.surface`), about three grain diameters.
OPTICAL_PERSISTENCE = 5.6e-3


@njit(cache=True)
def _cover(px, pz, r, xc, dz, out):
    nxc, nz = out.shape
    for i in range(px.size):
        ri = r[i]
        if ri <= 0.0:
            continue
        c0 = np.searchsorted(xc, px[i] - ri)
        for c in range(c0, nxc):
            dx = xc[c] - px[i]
            if dx >= ri:
                break
            a2 = ri * ri - dx * dx
            if a2 <= 0.0:
                continue
            a = math.sqrt(a2)
            k0 = int(math.ceil((pz[i] - a) / dz - 0.5))
            k1 = int(math.floor((pz[i] + a) / dz - 0.5))
            if k0 < 0:
                k0 = 0
            if k1 > nz - 1:
                k1 = nz - 1
            top = pz[i] + a
            for k in range(k0, k1 + 1):
                if top > out[c, k]:
                    out[c, k] = top


def projected_cover(x, z, radius, x_cells, dz: float, nz: int) -> np.ndarray:
    """The projection on the x-z plane, ``(len(x_cells), nz)``: 0 where no particle disc
    (radius ``radius`` around (``x``, ``z``), m) covers the cell centre (``x_cells[c]``,
    (k + 1/2) dz), else the highest top (m) over the sub-column x = ``x_cells[c]`` of
    the discs that cover it (so covered = ``> 0``; z > 0 in a heap). ``x_cells``
    increasing."""
    out = np.zeros((len(x_cells), int(nz)), np.float64)
    _cover(np.ascontiguousarray(x, dtype=np.float64), np.ascontiguousarray(z, np.float64),
           np.ascontiguousarray(radius, np.float64),
           np.ascontiguousarray(x_cells, np.float64), float(dz), out)
    return out


def sub_column_centres(x_edges, n_sub: int) -> np.ndarray:
    """Centres (m) of ``n_sub`` equal sub-columns in each column between ``x_edges``."""
    e = np.asarray(x_edges, dtype=float)
    frac = (np.arange(n_sub) + 0.5) / n_sub
    return (e[:-1, None] + np.diff(e)[:, None] * frac[None, :]).ravel()


def coverage_profile(x, z, radius, x_edges, resolution: float = OPTICAL_RESOLUTION,
                     z_top: float | None = None):
    """Projected area coverage c (columns between ``x_edges``, z cells): returns
    ``(coverage (ncol, nz), z_cells (nz))``, c the fraction of a column's width covered by
    particle discs at height z (cells of ``resolution`` m in x and z)."""
    cov, n_sub, zc = _cover_cells(x, z, radius, x_edges, resolution, z_top)
    return (cov > 0).reshape(-1, n_sub, zc.size).mean(axis=1), zc


def _cover_cells(x, z, radius, x_edges, resolution, z_top=None):
    x_edges = np.asarray(x_edges, dtype=float)
    widths = np.diff(x_edges)
    n_sub = max(1, int(round(float(np.max(widths)) / resolution)))
    xc = sub_column_centres(x_edges, n_sub)
    z = np.asarray(z, dtype=float)
    r = np.asarray(radius, dtype=float)
    if z_top is None:
        z_top = float(np.max(z + r)) if r.size else resolution
    nz = max(1, int(math.ceil(z_top / resolution))) + 1  # the top cell stays empty
    return projected_cover(x, z, r, xc, resolution, nz), n_sub, \
        resolution * (np.arange(nz) + 0.5)


@njit(cache=True)
def _tops(cov, m, fill, dz, out):
    nc, nz = cov.shape
    need = fill * m - 1e-9
    for c in range(nc):
        out[c] = np.nan
        for k in range(nz - 1, -1, -1):
            if cov[c, k] <= 0.0:
                continue
            n = 0
            for j in range(k, k - m, -1):
                if j < 0 or cov[c, j] > 0.0:  # below the floor counts as covered
                    n += 1
            if n >= need:
                out[c] = max(cov[c, k], (k + 0.5) * dz)  # the exact top of the discs
                break


def sub_column_tops(cover, dz: float, persistence: float, fill: float = 0.6) -> np.ndarray:
    """Top of the visible heap in every sub-column of ``cover (ncol, nz)``
    (:func:`projected_cover`, cells of ``dz`` m): scanning down, the first covered cell
    with at least ``fill`` of the cells over ``persistence`` (m) from it downward covered
    (a grain in flight, followed by background, is skipped); returns the exact top (m) of
    the discs covering that cell in the sub-column; NaN if none."""
    out = np.empty(cover.shape[0])
    m = max(1, int(round(persistence / dz)))
    _tops(np.ascontiguousarray(cover, np.float64), m, float(fill), float(dz), out)
    return out


def optical_surface_height(x, z, radius, x_edges, resolution: float = OPTICAL_RESOLUTION,
                           persistence: float = OPTICAL_PERSISTENCE, fill: float = 0.6):
    """h_opt (m) of one frame on the columns between ``x_edges``: the height below which
    half of the column's width is covered by the visible heap, i.e. the median over its
    sub-columns of their tops (:func:`sub_column_tops` with ``persistence`` m and
    ``fill``); NaN for a column where fewer than half the sub-columns have a top.
    Particle centres ``x``, ``z`` and ``radius`` in m (y is irrelevant: the projection
    through the gap)."""
    cov, n_sub, _ = _cover_cells(x, z, radius, x_edges, resolution)
    tops = sub_column_tops(cov, resolution, persistence, fill).reshape(-1, n_sub)
    ok = np.isfinite(tops).sum(axis=1) >= 0.5 * n_sub
    with np.errstate(invalid="ignore"):
        h = np.nanmedian(np.where(ok[:, None], tops, np.nan), axis=1) if ok.any() else \
            np.full(tops.shape[0], np.nan)
    return np.where(ok, h, np.nan)


def mask_feed_zone(h, x_surface, feed_zone_width: float):
    """``h (..., nxs)`` with the columns (centres ``x_surface``, equal widths, m) lying
    wholly inside the feed zone ``x <= feed_zone_width`` set to NaN (the falling stream
    hides the surface there)."""
    h = np.array(h, dtype=float)
    xs = np.asarray(x_surface, dtype=float)
    if feed_zone_width and feed_zone_width > 0 and xs.size:
        half = 0.5 * (xs[1] - xs[0]) if xs.size > 1 else 0.0
        h[..., xs + half <= feed_zone_width + 1e-9] = np.nan
    return h
