"""Volumetric binning of spheres on a regular (x, z) grid, gap-averaged.

Each particle's volume V_p = 4/3 pi r^3 is shared among the bins it overlaps. The share of
bin (i, k) is w_x,i * w_z,k, where w_x,i is the exact fraction of the sphere's volume
between the bin's x faces (a difference of two spherical caps) and likewise w_z,k in z.
The product is exact for the marginals (the volume in every column and every row of bins
is exact) and conserves each particle's volume; only the split between corner bins is
approximate. With 10 mm x 2 mm bins and d = 2 mm, a particle touches at most two bins in
each direction.

Accumulated per bin (i, k):

* ``volume``   sum of V_p w     (m^3)
* ``momentum`` sum of V_p w u_p (m^4/s), u_p the particle's x velocity

so that the gap-averaged packing fraction is phi = volume / (dx dz T) and the
volume-weighted bin velocity is u = momentum / volume. Sums over several frames are the
time average over a window.

Two implementations side by side: :func:`bin_volume_numpy` (readable, ``np.add.at``) and
:func:`bin_volume` (numba, ``cache=True``), which the tests check against each other.
"""

from __future__ import annotations

import numpy as np

from ..heap.sampling import bin_volume_2d


def cap_fraction(s, r):
    """Fraction of a sphere of radius ``r`` lying below the plane at signed distance ``s``
    from its centre (0 for s <= -r, 1 for s >= r): ``h^2 (3r - h) / (4 r^3)``, h = s + r."""
    h = np.clip(np.asarray(s, dtype=float) + r, 0.0, 2.0 * r)
    return h * h * (3.0 * r - h) / (4.0 * r**3)


# The volumetric binning kernel is the heap samplers' own (one kernel for the fields a run
# samples on the fly and for the fields measured afterwards from snapshots or dumps).
_bin_kernel = bin_volume_2d


def _check_grid(x_edges, z_edges):
    x_edges = np.asarray(x_edges, dtype=float)
    z_edges = np.asarray(z_edges, dtype=float)
    for name, e in (("x_edges", x_edges), ("z_edges", z_edges)):
        if e.ndim != 1 or e.size < 2:
            raise ValueError(f"{name}: need at least two edges")
        d = np.diff(e)
        if np.any(d <= 0) or not np.allclose(d, d[0], rtol=1e-9, atol=0):
            raise ValueError(f"{name}: edges must be increasing and equally spaced")
    return x_edges, z_edges


def bin_volume(position, radius, velocity_x, x_edges, z_edges, volume=None, momentum=None):
    """Volumetric binning (numba). ``position (N,3)`` or ``(N,2)`` as (x, [y,] z) in m,
    ``radius (N)`` m, ``velocity_x (N)`` m/s, equally spaced ``x_edges``, ``z_edges`` (m).

    Returns ``(volume, momentum)`` of shape ``(nx, nz)`` (m^3, m^4/s); pass existing arrays
    to accumulate over frames.
    """
    x_edges, z_edges = _check_grid(x_edges, z_edges)
    position = np.asarray(position, dtype=np.float64)
    px = np.ascontiguousarray(position[:, 0])
    pz = np.ascontiguousarray(position[:, -1])
    nx, nz = x_edges.size - 1, z_edges.size - 1
    if volume is None:
        volume = np.zeros((nx, nz))
    if momentum is None:
        momentum = np.zeros((nx, nz))
    radius = np.ascontiguousarray(radius, dtype=np.float64)
    velocity_x = np.ascontiguousarray(velocity_x, dtype=np.float64)
    keep = radius > 0.0  # a zero-size particle has no volume to bin
    if not keep.all():
        px, pz, radius, velocity_x = px[keep], pz[keep], radius[keep], velocity_x[keep]
    _bin_kernel(
        px, pz, radius, velocity_x,
        float(x_edges[0]), float(x_edges[1] - x_edges[0]), nx,
        float(z_edges[0]), float(z_edges[1] - z_edges[0]), nz, volume, momentum,
    )
    return volume, momentum


def bin_volume_numpy(position, radius, velocity_x, x_edges, z_edges):
    """The same binning as :func:`bin_volume` in plain numpy (reference for tests)."""
    x_edges, z_edges = _check_grid(x_edges, z_edges)
    position = np.asarray(position, dtype=float)
    px, pz = position[:, 0], position[:, -1]
    r = np.asarray(radius, dtype=float)
    u = np.asarray(velocity_x, dtype=float)
    nx, nz = x_edges.size - 1, z_edges.size - 1
    dx, dz = x_edges[1] - x_edges[0], z_edges[1] - z_edges[0]
    vp = 4.0 / 3.0 * np.pi * r**3
    volume = np.zeros((nx, nz))
    momentum = np.zeros((nx, nz))
    span_x = int(np.ceil(2 * r.max() / dx)) + 1 if r.size else 1
    span_z = int(np.ceil(2 * r.max() / dz)) + 1 if r.size else 1
    i0 = np.floor((px - r - x_edges[0]) / dx).astype(int)
    k0 = np.floor((pz - r - z_edges[0]) / dz).astype(int)
    for a in range(span_x):
        i = i0 + a
        lo = x_edges[0] + i * dx - px
        wx = cap_fraction(lo + dx, r) - cap_fraction(lo, r)
        for b in range(span_z):
            k = k0 + b
            loz = z_edges[0] + k * dz - pz
            wz = cap_fraction(loz + dz, r) - cap_fraction(loz, r)
            w = vp * wx * wz
            ok = (i >= 0) & (i < nx) & (k >= 0) & (k < nz) & (w > 0)
            np.add.at(volume, (i[ok], k[ok]), w[ok])
            np.add.at(momentum, (i[ok], k[ok]), w[ok] * u[ok])
    return volume, momentum


def bin_edges(lo: float, hi: float, width: float) -> np.ndarray:
    """Equally spaced edges of bins of ``width`` (m) covering [lo, hi] (the last bin may
    stick out past ``hi``)."""
    n = max(1, int(np.ceil((hi - lo) / width - 1e-9)))
    return lo + width * np.arange(n + 1)


def centres(edges: np.ndarray) -> np.ndarray:
    return 0.5 * (edges[1:] + edges[:-1])
