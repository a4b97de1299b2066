"""On-the-fly fields of the bounded heap: volumetric binning of u and phi, surface height.

The paper (Xiao et al., DEM paragraph) bins the horizontal velocity u(x, z) and the packing
fraction phi(x, z) on 10 mm x 2 mm bins with a volumetric method, averages over 0.05 s,
and measures the free surface h(x, t) on 5 mm bins. Here:

* Volumetric binning: the volume of each sphere is split among the bins it overlaps. The
  split is separable, f_x(i) f_z(j), where f_z(j) is the exact fraction of the sphere's
  volume between the planes z_j and z_{j+1} (spherical caps; likewise for x). The
  fractions of each particle sum to 1, so the binned volume is exactly the particle volume.
  phi = binned solid volume / (dx dz T) (gap-averaged), u = volume-weighted mean of v_x.
* Surface height h on each surface bin: the same binning on a fine vertical profile
  (d/2); h is the highest height at which the gap-averaged packing fraction, coming down
  from above, first stays at or above ``surface_fraction * phi_bar`` for two consecutive
  fine bins, interpolated linearly inside the bin. The dilute falling stream in the feed
  zone stays far below that threshold.
* Window averages: phi is the mean over the samples of the window, u the ratio of the
  window sums of u-weighted and plain volume (a mass-weighted mean), h the mean of the
  instantaneous heights.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, inline="always")
def _below_fraction(u: float) -> float:
    """Fraction of a unit sphere's volume below the plane at signed distance u (in radii)
    from its centre (u clipped to [-1, 1])."""
    if u <= -1.0:
        return 0.0
    if u >= 1.0:
        return 1.0
    return 0.25 * (2.0 + 3.0 * u - u * u * u)


@numba.njit(cache=True)
def bin_volume_2d(
    x, z, radius, weight, x0, dx, nx, z0, dz, nz, out_volume, out_weighted
):
    """Add every sphere's volume (and volume * weight) to a regular (x, z) grid.

    ``x``, ``z``, ``radius`` (m) and ``weight`` (any unit, e.g. v_x in m/s) are 1-D arrays;
    the grid starts at (x0, z0) with bins (dx, dz) (m) and shape (nx, nz). Volume is added
    to ``out_volume`` (m^3) and volume * weight to ``out_weighted``; parts of a sphere
    outside the grid are dropped. Serial: the sum order is fixed, results reproducible.
    """
    n = x.shape[0]
    fx = np.empty(8)
    fz = np.empty(64)
    for p in range(n):
        r = radius[p]
        vol = 4.0 / 3.0 * np.pi * r * r * r
        ilo = int(np.floor((x[p] - r - x0) / dx))
        ihi = int(np.floor((x[p] + r - x0) / dx))
        jlo = int(np.floor((z[p] - r - z0) / dz))
        jhi = int(np.floor((z[p] + r - z0) / dz))
        if ihi < 0 or ilo >= nx or jhi < 0 or jlo >= nz:
            continue
        ni = ihi - ilo + 1
        nj = jhi - jlo + 1
        if ni > fx.shape[0]:
            fx = np.empty(ni)
        if nj > fz.shape[0]:
            fz = np.empty(nj)
        prev = 0.0
        for k in range(ni):
            edge = x0 + (ilo + k + 1) * dx
            cur = _below_fraction((edge - x[p]) / r)
            fx[k] = cur - prev
            prev = cur
        prev = 0.0
        for k in range(nj):
            edge = z0 + (jlo + k + 1) * dz
            cur = _below_fraction((edge - z[p]) / r)
            fz[k] = cur - prev
            prev = cur
        w = weight[p]
        for a in range(ni):
            i = ilo + a
            if i < 0 or i >= nx or fx[a] == 0.0:
                continue
            for b in range(nj):
                j = jlo + b
                if j < 0 or j >= nz:
                    continue
                v = vol * fx[a] * fz[b]
                out_volume[i, j] += v
                out_weighted[i, j] += v * w


def surface_from_profile(phi_profile: np.ndarray, z_centres: np.ndarray, threshold: float):
    """Surface height of each column of a gap-averaged packing-fraction profile.

    ``phi_profile`` has shape (ncol, nz) on fine bins with centres ``z_centres`` (m). Coming
    down from the top, the surface is the first height where phi reaches ``threshold`` and
    the bin below is also at or above it; linear interpolation between bin centres. NaN
    for a column without such a pair. Returns heights in m, shape (ncol,).
    """
    ncol, nz = phi_profile.shape
    out = np.full(ncol, np.nan)
    dense = phi_profile >= threshold
    pair = dense[:, 1:] & dense[:, :-1]  # pair[:, j]: bins j and j+1 dense
    for c in range(ncol):
        idx = np.flatnonzero(pair[c])
        if idx.size == 0:
            continue
        j = idx[-1] + 1  # the upper bin of the highest dense pair
        zc = z_centres[j]
        if j + 1 < nz:
            p0, p1 = phi_profile[c, j], phi_profile[c, j + 1]
            frac = (p0 - threshold) / (p0 - p1) if p0 > p1 else 0.0
            out[c] = zc + min(max(frac, 0.0), 1.0) * (z_centres[1] - z_centres[0])
        else:
            out[c] = zc
    return out


class Grid:
    """A regular (x, z) grid from x = 0 to ``width`` and z = 0 to ``height`` (m)."""

    def __init__(self, width: float, height: float, dx: float, dz: float):
        self.dx, self.dz = float(dx), float(dz)
        self.nx = max(1, int(round(width / dx)))
        self.dx = width / self.nx  # bins tile the width exactly
        self.nz = max(1, int(np.ceil(height / dz)))
        self.x = (np.arange(self.nx) + 0.5) * self.dx
        self.z = (np.arange(self.nz) + 0.5) * self.dz

    def bin(self, position, radius, weight=None):
        """Binned volume (m^3) and volume * weight on this grid."""
        vol = np.zeros((self.nx, self.nz))
        wsum = np.zeros((self.nx, self.nz))
        if position.shape[0]:
            w = np.zeros(position.shape[0]) if weight is None else np.ascontiguousarray(weight)
            bin_volume_2d(
                np.ascontiguousarray(position[:, 0]), np.ascontiguousarray(position[:, 2]),
                np.ascontiguousarray(radius), w, 0.0, self.dx, self.nx, 0.0, self.dz,
                self.nz, vol, wsum,
            )
        return vol, wsum


class FieldSampler:
    """Accumulates samples of u, phi and h and closes them into window averages.

    ``width``, ``height``, ``gap`` (m) give the box; ``phi_bar`` the mean packing fraction.
    The state (window sums) is plain arrays, saved in checkpoints (:meth:`state_arrays`).
    """

    def __init__(self, width, height, gap, phi_bar, dx, dz, surface_bin, d_mean,
                 surface_fraction=0.5):
        self.gap = float(gap)
        self.phi_bar = float(phi_bar)
        self.grid = Grid(width, height, dx, dz)
        self.sgrid = Grid(width, height, surface_bin, d_mean / 2)
        self.threshold = surface_fraction * phi_bar
        self.static_volume = np.zeros((self.grid.nx, self.grid.nz))
        self.reset()
        self.last_surface = np.full(self.sgrid.nx, np.nan)

    # --- state ----------------------------------------------------------------------
    def reset(self):
        g, s = self.grid, self.sgrid
        self.vol_sum = np.zeros((g.nx, g.nz))
        self.mom_sum = np.zeros((g.nx, g.nz))
        self.h_sum = np.zeros(s.nx)
        self.h_count = np.zeros(s.nx, dtype=np.int64)
        self.n_samples = 0

    def state_arrays(self) -> dict[str, np.ndarray]:
        return {
            "vol_sum": self.vol_sum, "mom_sum": self.mom_sum, "h_sum": self.h_sum,
            "h_count": self.h_count, "n_samples": np.array(self.n_samples),
            "static_volume": self.static_volume, "last_surface": self.last_surface,
        }

    def load_state(self, d: dict[str, np.ndarray]):
        self.vol_sum = np.array(d["vol_sum"], dtype=float)
        self.mom_sum = np.array(d["mom_sum"], dtype=float)
        self.h_sum = np.array(d["h_sum"], dtype=float)
        self.h_count = np.array(d["h_count"], dtype=np.int64)
        self.n_samples = int(d["n_samples"])
        self.static_volume = np.array(d["static_volume"], dtype=float)
        self.last_surface = np.array(d["last_surface"], dtype=float)

    # --- measurements ---------------------------------------------------------------
    def surface_height(self, position, radius) -> np.ndarray:
        """Instantaneous surface height h (m) on the surface bins (NaN: no surface)."""
        s = self.sgrid
        vol, _ = s.bin(position, radius)
        phi = vol / (s.dx * s.dz * self.gap)
        return surface_from_profile(phi, s.z, self.threshold)

    def add_static(self, position, radius):
        """Particles that left the active arrays keep contributing to phi."""
        vol, _ = self.grid.bin(position, radius)
        self.static_volume += vol

    def sample(self, position, velocity, radius) -> np.ndarray:
        """Add one sample of the live particles; returns the instantaneous surface (m)."""
        vol, mom = self.grid.bin(position, radius, velocity[:, 0])
        self.vol_sum += vol + self.static_volume
        self.mom_sum += mom
        h = self.surface_height(position, radius)
        ok = np.isfinite(h)
        self.h_sum[ok] += h[ok]
        self.h_count[ok] += 1
        self.n_samples += 1
        self.last_surface = h
        return h

    def close_window(self):
        """Window averages (surface_height (nxs), velocity_x (nx, nz), packing_fraction
        (nx, nz)); then start a new window."""
        g = self.grid
        n = max(self.n_samples, 1)
        phi = self.vol_sum / (n * g.dx * g.dz * self.gap)
        with np.errstate(invalid="ignore", divide="ignore"):
            u = np.where(self.vol_sum > 0, self.mom_sum / self.vol_sum, np.nan)
            h = np.where(self.h_count > 0, self.h_sum / np.maximum(self.h_count, 1), np.nan)
        self.reset()
        return h, u, phi


def fill_nan_nearest(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Replace NaNs of y(x) by linear interpolation / nearest-end extrapolation."""
    ok = np.isfinite(y)
    if ok.all():
        return y
    if not ok.any():
        return np.zeros_like(y)
    return np.interp(x, x[ok], y[ok])


def local_surface(x_particles, x_bins, surface):
    """Surface height at each particle's x (m), interpolated from the bin heights."""
    return np.interp(x_particles, x_bins, fill_nan_nearest(x_bins, surface))
