"""Coarse-grained (CG) continuum fields from particles, averaged over the gap.

The binning of :mod:`.fields` (10 mm x 2 mm cells) is the paper's method and the default.
This module adds the kernel coarse-graining of Goldhirsch (Granular Matter 12, 2010) and
Weinhart, Thornton, Luding & Bokhove (Granular Matter 14, 2012), as in MercuryDPM's
MercuryCG: every particle i spreads its mass m_i over space with a kernel phi(r - r_i),

    rho(r)   = (1/T) sum_i m_i phi(r - r_i)                  density (kg/m^3)
    p(r)     = (1/T) sum_i m_i v_i phi(r - r_i)              momentum density
    V(r)     = p / rho                                       velocity (u, w)
    sigma^k  = (1/T) sum_i m_i v'_i v'_i phi(r - r_i),       v'_i = v_i - V(r)
             = (1/T) sum_i m_i v_i v_i phi - rho V V         kinetic stress (Pa)
    T_g      = tr(sigma^k) / (3 rho)                         granular temperature (m^2/s^2)
    phi_s    = (1/T) sum_i (4/3 pi r_i^3) phi(r - r_i)       packing fraction

with r = (x, z) and phi a *two-dimensional* kernel: the 3D kernel integrated over the gap
direction y, so that (1/T) x [areal density] is the gap average of the 3D field. The
kernel conserves mass and momentum exactly, and rho, p satisfy the continuity equation
d rho/dt + div p = 0 identically (Goldhirsch 2010); :func:`point_sums` gives div p from
the kernel's analytic gradient, so that this can be checked on a run.

Kernels (``width`` w is the per-axis standard deviation of the 2D kernel for both):

* ``gauss``: phi(r) = A (exp(-r^2 / 2 w^2) - exp(-c^2 / 2 w^2)) for r < c = 3 w (the
  cutoff of MercuryCG), shifted by its value at the cutoff so that it is continuous (a
  kernel with a jump at r = c breaks the continuity equation: particles crossing the
  circle change rho by a finite amount) and normalised to unit integral over the disc;
* ``lucy``: phi(r) = 5 / (pi c^2) (1 + 3 s)(1 - s)^3, s = r/c < 1 (Lucy's polynomial in
  2D, unit integral), with c = sqrt(56/5) w = 3.35 w, which gives it the standard
  deviation w of an untruncated Gaussian of width w.

Near the walls (x = 0, x = W, the floor z = 0) part of a kernel lies outside the box; by
default (``boundary="renormalise"``) every node's sums are divided by the kernel's mass
inside the box (computed by quadrature), so that a uniform packing stays uniform up to the
walls. Farther than c from every wall the factor is exactly 1 and the continuity equation
holds exactly; ``boundary="none"`` keeps the plain sums everywhere.

Contact stress, where the frames carry the contact forces (snapshots of our engine's runs
store them: ``/snapshots/N/contacts``), after Weinhart et al. (2012, Eq. 15):

    sigma^c_ab(r) = (1/T) sum_contacts f_a b_b int_0^1 phi(r - r_j - s b) ds,
    b = r_i - r_j,  f the force on i from j,

positive in compression (for a repulsive contact f is parallel to b); the line integral
along the branch vector is done by Gauss-Legendre quadrature (3 points per kernel width
along the longest branch, 3 to 24; :func:`line_quadrature`). Only the x-z
components (xx, zz, xz, zx) are formed: the front and back walls' contacts have branch
vectors along y and add nothing to them, so leaving wall contacts out is exact for these
components away from the floor and the end walls. The stress is complete only where every
contact was evaluated: frozen-frozen pairs of a run with static-bed skipping are never
listed and particles moved to ``/static`` are gone, so ``contact_stress_*`` is NaN where
frozen or static particles make up more than 1 % of the node's solid volume. LAMMPS dumps
get their forces from ``dump local`` contact files (``--contacts``,
:mod:`heapflow.io.local_dump`), matched to the atom frames by timestep. The total stress,
pressure, shear stress, mu = tau/p, shear rate and inertial number follow
(:mod:`heapflow.analysis.rheology`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import DataFileError, HeapflowError
from .base import AnalysisBase, Results
from .cg_frames import Particles, run_store_frames, with_contacts  # noqa: F401

KERNELS = ("gauss", "lucy")
BOUNDARIES = ("renormalise", "none")
#: Gaussian cutoff in units of w (MercuryCG).
GAUSS_CUTOFF = 3.0
#: Lucy cutoff in units of w: c = sqrt(56/5) w gives the 2D Lucy kernel standard deviation w.
LUCY_CUTOFF = math.sqrt(56.0 / 5.0)
#: Default flowing-layer threshold: delta is the depth where u falls to 10 % of u(h).
FLOWING_FRACTION = 0.1
#: Below this surface speed (m/s) a column does not flow: delta is NaN.
FLOWING_MIN_SPEED = 1e-3
#: Default node spacing in x (m): the 5 mm surface columns of the binning.
CG_DX = 0.005
#: Pairs (node, particle) handled at once: bounds memory (about 100 bytes a pair).
_CHUNK_PAIRS = 2_000_000


@dataclass(frozen=True)
class Kernel:
    """A normalised 2D coarse-graining kernel: ``kind`` (gauss | lucy) and ``width`` w,
    its per-axis standard deviation (m)."""

    kind: str = "gauss"
    width: float = 0.002

    def __post_init__(self):
        if self.kind not in KERNELS:
            raise HeapflowError(f"cg kernel: one of {', '.join(KERNELS)}, got {self.kind!r}")
        if not (np.isfinite(self.width) and self.width > 0):
            raise HeapflowError(f"cg width: must be > 0 m, got {self.width!r}")

    @property
    def cutoff(self) -> float:
        """Support radius c (m)."""
        return (GAUSS_CUTOFF if self.kind == "gauss" else LUCY_CUTOFF) * self.width

    @property
    def std(self) -> float:
        """The kernel's per-axis standard deviation (m): w for Lucy; for the Gaussian cut
        at 3 w and shifted to vanish there, 0.938 w."""
        w, c = self.width, self.cutoff
        if self.kind == "lucy":
            return c * math.sqrt(5.0 / 56.0)
        big_u = 0.5 * (c / w) ** 2
        e = math.exp(-big_u)
        norm = 2 * math.pi * w * w * (1 - e) - math.pi * c * c * e
        var = math.pi * (2 * w**4 * (1 - (1 + big_u) * e) - e * c**4 / 4) / norm
        return math.sqrt(var)

    def __call__(self, r) -> np.ndarray:
        """phi(r) (1/m^2), zero for r >= c."""
        r = np.asarray(r, dtype=float)
        w, c = self.width, self.cutoff
        if self.kind == "gauss":
            e = math.exp(-0.5 * (c / w) ** 2)
            norm = 2 * math.pi * w * w * (1 - e) - math.pi * c * c * e
            val = (np.exp(-0.5 * (r / w) ** 2) - e) / norm
        else:
            s = r / c
            val = 5.0 / (math.pi * c * c) * (1 + 3 * s) * (1 - s) ** 3
        return np.where(r < c, val, 0.0)

    def dphi_dr_over_r(self, r) -> np.ndarray:
        """phi'(r) / r (1/m^4): grad phi(d) = this times d."""
        r = np.asarray(r, dtype=float)
        w, c = self.width, self.cutoff
        if self.kind == "gauss":
            e = math.exp(-0.5 * (c / w) ** 2)
            norm = 2 * math.pi * w * w * (1 - e) - math.pi * c * c * e
            val = -np.exp(-0.5 * (r / w) ** 2) / (norm * w * w)
        else:
            s = r / c
            val = -60.0 / (math.pi * c**4) * (1 - s) ** 2
        return np.where(r < c, val, 0.0)


#: Gauss-Legendre points per kernel width along a branch vector (at least
#: :data:`GL_MIN`, at most :data:`GL_MAX`): the line integral's quadrature error. Measured
#: on a settled column (tests/test_cg_stress_checks.py): with 3 points for a branch of 2 w
#: (w = d/2) the stress's divergence misses gravity by 1.3 % (Gauss) and with b = 4 w by
#: 11 %; with 3 points per w, 0.5 % and 1.2 %.
GL_PER_WIDTH = 3.0
GL_MIN, GL_MAX = 3, 24


def line_quadrature(branch_max: float, width: float) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre points s and weights on [0, 1] for branches up to ``branch_max``
    (m) and a kernel of width ``width`` (m): :data:`GL_PER_WIDTH` points per width."""
    n = int(np.clip(math.ceil(GL_PER_WIDTH * branch_max / width), GL_MIN, GL_MAX))
    x, w = np.polynomial.legendre.leggauss(n)
    return 0.5 + 0.5 * x, 0.5 * w
#: Contact stress components formed (x-z plane).
CONTACT_COMPONENTS = ("xx", "zz", "xz", "zx")
#: Above this share of frozen/static solid volume at a node the contact stress is NaN.
FROZEN_SHARE_MAX = 0.01


def _pairs(points: np.ndarray, xz: np.ndarray, cutoff: float, tree=None):
    """Yield ``(node, particle, d (P,2), r (P))`` for every node-particle pair closer than
    ``cutoff``, d = node - particle, in chunks of nodes (cKDTree neighbour search)."""
    from scipy.spatial import cKDTree

    tree = cKDTree(xz) if tree is None else tree
    m = points.shape[0]
    if m == 0 or xz.shape[0] == 0:
        return
    # expected pairs per node: the particles' areal number density times the disc area
    lo, hi = xz.min(axis=0), xz.max(axis=0)
    area = max((hi[0] - lo[0] + 2 * cutoff) * (hi[1] - lo[1] + 2 * cutoff), cutoff**2)
    per_node = max(1.0, xz.shape[0] / area * math.pi * cutoff**2)
    step = max(1, int(_CHUNK_PAIRS / per_node))
    for s in range(0, m, step):
        block = points[s:s + step]
        lists = tree.query_ball_point(block, cutoff, return_sorted=False)
        counts = np.fromiter((len(v) for v in lists), dtype=np.int64, count=len(lists))
        if counts.sum() == 0:
            continue
        part = np.fromiter((j for v in lists for j in v), dtype=np.int64,
                           count=int(counts.sum()))
        node = np.repeat(np.arange(s, s + block.shape[0]), counts)
        d = points[node] - xz[part]
        r = np.hypot(d[:, 0], d[:, 1])
        keep = r < cutoff
        yield node[keep], part[keep], d[keep], r[keep]


#: Sums kept by :func:`point_sums`: name -> per-particle weight (before the kernel).
_SUM_NAMES = ("density", "packing_fraction", "momentum_x", "momentum_y", "momentum_z",
              "mvv_xx", "mvv_yy", "mvv_zz", "mvv_xz")


def point_sums(points, frame: Particles, kernel: Kernel, gap: float, density: float,
               divergence: bool = False) -> dict:
    """Kernel sums at ``points (M,2)`` (x, z in m) for one frame, divided by the gap T:
    ``density`` rho (kg/m^3), ``packing_fraction``, ``momentum_{x,y,z}`` (kg/m^2/s),
    ``mvv_{xx,yy,zz,xz}`` (sum m v_a v_b phi / T, Pa), and with ``divergence`` the
    analytic ``div_momentum`` = d p_x/dx + d p_z/dz (kg/m^3/s). ``density``: the particles'
    material density (kg/m^3). No boundary correction."""
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    pos, vel = np.asarray(frame.position, float), np.asarray(frame.velocity, float)
    rad = np.asarray(frame.radius, float)
    vol = 4.0 / 3.0 * math.pi * rad**3
    mass = density * vol
    weights = {
        "density": mass, "packing_fraction": vol,
        "momentum_x": mass * vel[:, 0], "momentum_y": mass * vel[:, 1],
        "momentum_z": mass * vel[:, 2],
        "mvv_xx": mass * vel[:, 0] ** 2, "mvv_yy": mass * vel[:, 1] ** 2,
        "mvv_zz": mass * vel[:, 2] ** 2, "mvv_xz": mass * vel[:, 0] * vel[:, 2],
    }
    m = points.shape[0]
    out = {k: np.zeros(m) for k in _SUM_NAMES}
    if divergence:
        out["div_momentum"] = np.zeros(m)
    xz = pos[:, [0, 2]]
    for node, part, d, r in _pairs(points, xz, kernel.cutoff):
        phi = kernel(r)
        for k in _SUM_NAMES:
            out[k] += np.bincount(node, weights=weights[k][part] * phi, minlength=m)
        if divergence:
            # grad_r phi(r - r_i) = phi'/r (r - r_i); div p = sum m_i v_i . grad phi
            g = kernel.dphi_dr_over_r(r)
            dot = weights["momentum_x"][part] * d[:, 0] + weights["momentum_z"][part] * d[:, 1]
            out["div_momentum"] += np.bincount(node, weights=dot * g, minlength=m)
    if frame.contacts is not None and frame.ids is not None:
        out.update(_contact_sums(points, frame, kernel))
    if frame.frozen is not None:
        fz = np.asarray(frame.frozen, bool)
        out["frozen_volume"] = np.zeros(m)
        for node, part, _, r in _pairs(points, xz[fz], kernel.cutoff):
            out["frozen_volume"] += np.bincount(node, weights=vol[fz][part] * kernel(r),
                                                minlength=m)
    for k in out:
        out[k] /= gap
    return out


def _contact_sums(points, frame: Particles, kernel: Kernel) -> dict:
    """sum_c f_a b_b int phi(r - r_j - s b) ds at ``points`` (not yet divided by T), for
    the x-z components (module doc)."""
    m = points.shape[0]
    out = {f"contact_stress_{ab}": np.zeros(m) for ab in CONTACT_COMPONENTS}
    c = frame.contacts
    ids = np.asarray(frame.ids, np.int64)
    order = np.argsort(ids)
    ia = np.searchsorted(ids, c["ids_a"], sorter=order)
    ib = np.searchsorted(ids, c["ids_b"], sorter=order)
    ok = (ia < ids.size) & (ib < ids.size)
    ra, rb = order[np.minimum(ia, ids.size - 1)], order[np.minimum(ib, ids.size - 1)]
    ok &= (ids[ra] == c["ids_a"]) & (ids[rb] == c["ids_b"])
    if not ok.any():
        return out
    pos = np.asarray(frame.position, float)
    f = np.asarray(c["force"], float)[ok]
    xa, xb = pos[ra[ok]][:, [0, 2]], pos[rb[ok]][:, [0, 2]]
    b = xa - xb
    fb = {"xx": f[:, 0] * b[:, 0], "zz": f[:, 2] * b[:, 1], "xz": f[:, 0] * b[:, 1],
          "zx": f[:, 2] * b[:, 0]}
    bmax = float(np.max(np.hypot(b[:, 0], b[:, 1])))
    for s, w in zip(*line_quadrature(bmax, kernel.width), strict=True):
        q = xb + s * b
        for node, part, _, r in _pairs(points, q, kernel.cutoff):
            phi = kernel(r) * w
            for ab in CONTACT_COMPONENTS:
                out[f"contact_stress_{ab}"] += np.bincount(node, weights=fb[ab][part] * phi,
                                                           minlength=m)
    return out


def inside_fraction(points, kernel: Kernel, lo, hi, n: int = 48) -> np.ndarray:
    """The kernel's mass inside the box ``lo <= (x, z) <= hi`` for a kernel centred at each
    of ``points (M,2)`` (midpoint quadrature on an n x n grid over its support; exactly 1
    for points farther than the cutoff from every face). ``hi`` may hold inf."""
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    c = kernel.cutoff
    out = np.ones(points.shape[0])
    near = np.any((points - lo < c) | (hi - points < c), axis=1)
    if not near.any():
        return out
    s = (np.arange(n) + 0.5) / n * 2 * c - c
    sx, sz = np.meshgrid(s, s, indexing="ij")
    wq = kernel(np.hypot(sx, sz)).ravel() * (2 * c / n) ** 2
    wq /= wq.sum()  # the discrete kernel's whole mass is 1
    sx, sz = sx.ravel(), sz.ravel()
    for i in np.flatnonzero(near):
        px, pz = points[i, 0] + sx, points[i, 1] + sz
        inside = (px >= lo[0]) & (px <= hi[0]) & (pz >= lo[1]) & (pz <= hi[1])
        out[i] = float(wq[inside].sum())
    return out


def frame_fields(frame: Particles, x, z, kernel: Kernel, gap: float, density: float,
                 correction=None) -> dict:
    """The kernel sums of :func:`point_sums` on the grid ``x (nx)`` x ``z (nz)`` (arrays
    ``(nx, nz)``), divided by ``correction (nx, nz)`` (the in-box kernel mass) if given,
    plus the frame's ``velocity_{x,y,z}`` = p / rho (NaN where rho = 0) and
    ``kinetic_stress_{xx,yy,zz,xz}`` = sum m v v phi / T - rho V V (Pa)."""
    x, z = np.asarray(x, float), np.asarray(z, float)
    X, Z = np.meshgrid(x, z, indexing="ij")
    sums = point_sums(np.column_stack([X.ravel(), Z.ravel()]), frame, kernel, gap, density)
    f = {k: v.reshape(x.size, z.size) for k, v in sums.items()}
    if correction is not None:
        for k in f:
            f[k] = f[k] / correction
    if "contact_stress_xx" in f and "frozen_volume" in f:
        # frozen-frozen contacts are not evaluated: no contact stress where they matter
        with np.errstate(invalid="ignore", divide="ignore"):
            share = np.where(f["packing_fraction"] > 0,
                             f["frozen_volume"] / f["packing_fraction"], 0.0)
        for ab in CONTACT_COMPONENTS:
            f[f"contact_stress_{ab}"] = np.where(share > FROZEN_SHARE_MAX, np.nan,
                                                 f[f"contact_stress_{ab}"])
    rho = f["density"]
    with np.errstate(invalid="ignore", divide="ignore"):
        for a in "xyz":
            f[f"velocity_{a}"] = np.where(rho > 0, f[f"momentum_{a}"] / rho, np.nan)
    for ab in ("xx", "yy", "zz", "xz"):
        va, vb = f[f"velocity_{ab[0]}"], f[f"velocity_{ab[1]}"]
        f[f"kinetic_stress_{ab}"] = np.where(
            rho > 0, f[f"mvv_{ab}"] - rho * np.nan_to_num(va) * np.nan_to_num(vb), 0.0)
    return f


#: Fields averaged over the frames of a window (velocities are re-formed from the mean
#: momentum and density afterwards).
_AVERAGED = ("density", "packing_fraction", "momentum_x", "momentum_y", "momentum_z",
             "kinetic_stress_xx", "kinetic_stress_yy", "kinetic_stress_zz",
             "kinetic_stress_xz")


class CGFields(AnalysisBase):
    """Coarse-grained fields of a sequence of :class:`Particles` frames on nodes
    ``x = dx (i + 1/2)`` across ``[0, width]`` and ``z = dz (k + 1/2)`` from the floor up to
    the highest particle plus the cutoff.

    ``window`` (s): the fields of the frames whose times fall in one window of this
    length (counted from ``t_origin``) are averaged (rho, phi, p, sigma^k frame by frame;
    then V = <p> / <rho>, T_g = tr<sigma^k> / (3 <rho>)); None keeps every frame.
    ``density``: material density (kg/m^3). ``boundary``: renormalise | none (module doc).
    ``run()`` (:class:`~heapflow.analysis.base.AnalysisBase`'s: frame by frame, an error
    for no frames) fills ``results`` (arrays ``(nt, nx, nz)``, plus ``t``, ``x``, ``z``)."""

    def __init__(self, frames: Iterable[Particles], width: float, gap: float,
                 kernel: Kernel, density: float = 2500.0, dx: float = CG_DX,
                 dz: float | None = None, window: float | None = None,
                 t_origin: float = 0.0, boundary: str = "renormalise"):
        if boundary not in BOUNDARIES:
            raise HeapflowError(f"cg boundary: one of {', '.join(BOUNDARIES)}, "
                                f"got {boundary!r}")
        super().__init__(frames)
        self.kernel = kernel
        self.width, self.gap, self.density = float(width), float(gap), float(density)
        self.dz = float(kernel.width / 2 if dz is None else dz)
        nx = max(1, int(round(self.width / dx)))
        self.dx = self.width / nx
        self.x = self.dx * (np.arange(nx) + 0.5)
        self.window, self.t_origin, self.boundary = window, float(t_origin), boundary
        self._corr: np.ndarray | None = None

    def _correction(self, z):
        if self.boundary == "none":
            return None
        if self._corr is None or self._corr.shape[1] < z.size:
            X, Z = np.meshgrid(self.x, z, indexing="ij")
            pts = np.column_stack([X.ravel(), Z.ravel()])
            self._corr = inside_fraction(pts, self.kernel, (0.0, 0.0),
                                         (self.width, np.inf)).reshape(X.shape)
        return self._corr[:, :z.size]

    def _key(self, t, i):
        if self.window is None:
            return i
        return int(np.floor((t - self.t_origin) / self.window + 1e-9))

    def _prepare(self) -> None:
        self._windows: list[tuple[list[float], dict]] = []
        self._wkey = None
        self._index = 0

    def _single_frame(self, fr) -> None:
        if not (fr.has_velocity_y and fr.has_velocity_z):
            raise DataFileError("--cg: the frames have no vy or vz (a dump without those "
                                "columns): the coarse-grained momentum and kinetic stress "
                                "need vx, vy and vz")
        top = float(np.max(fr.position[:, 2])) if fr.radius.size else 0.0
        nz = max(1, int(np.ceil((top + self.kernel.cutoff) / self.dz)))
        z = self.dz * (np.arange(nz) + 0.5)
        f = frame_fields(fr, self.x, z, self.kernel, self.gap, self.density,
                         self._correction(z))
        k = self._key(fr.time, self._index)
        self._index += 1
        if k != self._wkey:
            self._windows.append(([], {}))
            self._wkey = k
        times, acc = self._windows[-1]
        times.append(float(fr.time))
        contact = tuple(k for k in f if k.startswith("contact_stress_"))
        if contact:  # frames with contact forces (a contact dump may be sparser)
            acc["_contact_frames"] = acc.get("_contact_frames", 0) + 1
        for name in _AVERAGED + contact:
            acc[name] = _add_padded(acc.get(name), f[name])

    def _conclude(self) -> None:
        windows = self._windows
        nz = max(acc["density"].shape[1] for _, acc in windows)
        r = self.results
        r["t"] = np.array([np.mean(times) for times, _ in windows])
        r["x"], r["z"] = self.x, self.dz * (np.arange(nz) + 0.5)
        for name in _AVERAGED:
            r[name] = np.stack([_pad(acc[name], nz) / len(times) for times, acc in windows])
        # the contact stress: the mean over a window's frames that carry contact forces,
        # NaN in a window with none
        for name in _ENSEMBLE_SUMS[len(_AVERAGED):]:
            if any(name in acc for _, acc in windows):
                r[name] = np.stack([_pad(acc[name], nz) / acc["_contact_frames"]
                                    if name in acc else np.full((self.x.size, nz), np.nan)
                                    for _, acc in windows])
        _form_velocity_and_temperature(r)
        r["n_frames"] = np.array([len(times) for times, _ in windows])


def _form_velocity_and_temperature(r) -> None:
    """V = p / rho and T_g = tr(sigma^k) / (3 rho) from a results dict's (mean) sums."""
    rho = r["density"]
    with np.errstate(invalid="ignore", divide="ignore"):
        for a in "xyz":
            r[f"velocity_{a}"] = np.where(rho > 0, r[f"momentum_{a}"] / rho, np.nan)
        trace = r["kinetic_stress_xx"] + r["kinetic_stress_yy"] + r["kinetic_stress_zz"]
        r["granular_temperature"] = np.where(rho > 0, trace / (3 * rho), np.nan)


def _pad(a, nz):
    return a if a.shape[1] >= nz else np.pad(a, ((0, 0), (0, nz - a.shape[1])))


def _add_padded(acc, a):
    if acc is None:
        return a.copy()
    nz = max(acc.shape[1], a.shape[1])
    return _pad(acc, nz) + _pad(a, nz)


def flowing_layer_depth(velocity_x, z, h, fraction: float = FLOWING_FRACTION,
                        min_speed: float = FLOWING_MIN_SPEED) -> np.ndarray:
    """delta: depth (m) below the surface ``h (...)`` where the velocity profile
    ``velocity_x (..., nz)`` on nodes ``z (nz)`` first falls, scanning down from the
    surface, to ``fraction`` of the surface velocity u_s = u(h) (linear interpolation in
    z; the highest finite node's u when there is none above h), linearly interpolated
    between the two nodes that bracket the crossing. The whole
    column (delta = h) when it never falls that low; NaN where h is NaN or
    |u_s| < ``min_speed`` (no flow)."""
    u = np.asarray(velocity_x, dtype=float)
    z = np.asarray(z, dtype=float)
    h = np.asarray(h, dtype=float)
    lead = u.shape[:-1]
    uf = u.reshape(-1, z.size)
    hf = h.reshape(-1)
    out = np.full(hf.shape, np.nan)
    for i in np.flatnonzero(np.isfinite(hf)):  # one column at a time: nt * nx columns
        col = uf[i]
        ok = np.isfinite(col)
        if ok.sum() < 2:
            continue
        us = float(np.interp(hf[i], z[ok], col[ok]))
        if abs(us) < min_speed:
            continue
        below = ok & (z <= hf[i])
        idx = np.flatnonzero(below & (col * np.sign(us) <= fraction * abs(us)))
        if idx.size == 0:
            out[i] = hf[i]
            continue
        k = idx[-1]
        thr = fraction * us
        kk = min(k + 1, z.size - 1)
        z1, u1 = (z[kk], col[kk]) if z[kk] <= hf[i] and ok[kk] else (hf[i], us)
        frac = (thr - col[k]) / (u1 - col[k]) if u1 != col[k] else 0.0
        out[i] = hf[i] - (z[k] + np.clip(frac, 0.0, 1.0) * (z1 - z[k]))
    return out.reshape(lead)


# --- the fields Dataset ---------------------------------------------------------------


_CG_UNITS = {
    "density": ("kg m-3", "gap-averaged coarse-grained mass density rho"),
    "velocity_z": ("m/s", "vertical velocity w = p_z / rho (coarse-grained)"),
    "kinetic_stress_xx": ("Pa", "kinetic stress sigma^k_xx (coarse-grained)"),
    "kinetic_stress_xz": ("Pa", "kinetic stress sigma^k_xz (coarse-grained)"),
    "kinetic_stress_zz": ("Pa", "kinetic stress sigma^k_zz (coarse-grained)"),
    "kinetic_stress_yy": ("Pa", "kinetic stress sigma^k_yy (coarse-grained)"),
    "granular_temperature": ("m2 s-2", "granular temperature tr(sigma^k) / (3 rho)"),
    "flowing_layer_depth": ("m", "flowing-layer depth delta: u falls to a fraction of u(h)"),
    **{f"contact_stress_{ab}": ("Pa", f"contact stress sigma^c_{ab} (coarse-grained, "
                                      "compression positive; NaN where contacts are missing)")
       for ab in CONTACT_COMPONENTS},
}


def cg_dataset(res, info, kernel: Kernel, *, density: float, boundary: str,
               phi_bar="measured", slope_window: float = 0.05, rates: str = "bulk",
               flowing_fraction: float = FLOWING_FRACTION):
    """The fields Dataset (docs/contracts.md names) of :class:`CGFields` results ``res``:
    ``packing_fraction``, ``velocity_x`` on the CG nodes, ``surface_height`` from the CG
    packing fraction (phi falls to phi_bulk / 2, :mod:`.surface`, on the node columns),
    ``flux`` = (1/phi_bar) int phi u dz and the derived variables of
    :func:`heapflow.analysis.fields.derive_fields`; plus ``density``, ``velocity_z``,
    ``kinetic_stress_{xx,xz,zz,yy}``, ``granular_temperature``, ``flowing_layer_depth``."""
    from .fields import build_fields
    from .surface import bulk_packing_fraction, heap_packing_fraction, surface_height

    phi = res.packing_fraction
    phi_bulk = bulk_packing_fraction(phi)
    h = surface_height(phi, res.z, phi_bulk)
    pb = phi_bar
    if phi_bar == "measured":
        # as the binning's measured phi_bar, but only nodes deeper than the cutoff below
        # the surface, where the kernel does not reach the smeared surface
        d = float(info.diameter or 0.002)
        pb = heap_packing_fraction(phi, res.z, h - kernel.cutoff, floor=d, x=res.x,
                                   x_min=info.feed_zone_width)
        if not np.isfinite(pb):
            pb = float(info.phi_bar_nominal)
    ds = build_fields(res.t, res.x, res.z, res.velocity_x, phi, res.x, h, info,
                      phi_bar=pb, slope_window=slope_window, rates=rates)
    if phi_bar == "measured":
        ds.attrs["phi_bar_method"] = "measured"
        ds.attrs["phi_bar_definition"] = ("mean CG packing fraction of the nodes more than "
                                          "the cutoff below the surface, beyond the feed "
                                          "zone, above z = d")
    dims = ("t", "x", "z")
    for name in ("density", "velocity_z", "kinetic_stress_xx", "kinetic_stress_xz",
                 "kinetic_stress_zz", "kinetic_stress_yy", "granular_temperature"):
        ds[name] = (dims, np.asarray(res[name], float))
    ds["flowing_layer_depth"] = (("t", "x"), flowing_layer_depth(
        res.velocity_x, res.z, ds["surface_height"].values, fraction=flowing_fraction))
    has_contacts = "contact_stress_xx" in res
    if has_contacts:
        for ab in CONTACT_COMPONENTS:
            ds[f"contact_stress_{ab}"] = (dims, np.asarray(res[f"contact_stress_{ab}"], float))
    for name, (unit, long) in _CG_UNITS.items():
        if name in ds:
            ds[name].attrs.update(units=unit, long_name=long)
    if has_contacts:  # the total stress, p, tau, mu, gamma_dot and I (analysis.rheology)
        from .rheology import stress_fields

        stress_fields(ds, float(info.diameter or kernel.width), float(density))
    ds["velocity_x"].attrs["long_name"] = "horizontal velocity u = p_x / rho (coarse-grained)"
    ds["packing_fraction"].attrs["long_name"] = "gap-averaged coarse-grained solid fraction"
    ds.attrs.update(
        method="coarse-grained", cg_kernel=kernel.kind, cg_width=kernel.width,
        cg_cutoff=kernel.cutoff, cg_dx=float(res.x[1] - res.x[0]) if res.x.size > 1 else 0.0,
        cg_dz=float(res.z[1] - res.z[0]) if res.z.size > 1 else 0.0, cg_boundary=boundary,
        material_density=float(density), phi_bulk=float(phi_bulk),
        flowing_layer_fraction=float(flowing_fraction),
        flowing_layer_min_speed=FLOWING_MIN_SPEED,
        cg_reference="Goldhirsch, Granular Matter 12 (2010); Weinhart et al., Granular "
                     "Matter 14 (2012); MercuryDPM MercuryCG",
        contact_stress=("computed from the snapshots' contact forces (Weinhart et al. 2012, "
                        "Eq. 15; compression positive)" if has_contacts else
                        "not computed: the frames hold no contact forces (docs/measurement.md)"),
    )
    return ds


def _material_density(rundir: Path) -> tuple[float, str]:
    from ..io.runstore import read_run_config

    cfg = read_run_config(rundir)
    part = cfg.get("particles") if isinstance(cfg, dict) else None
    if isinstance(part, dict) and isinstance(part.get("density"), int | float):
        return float(part["density"]), "config.toml [particles] density"
    return 2500.0, "default (2500 kg/m^3, glass)"


@dataclass
class CGOptions:
    """The CG choices beyond the kernel: node spacing ``dx`` (m) and ``dz`` (m; default
    w/2), ``boundary`` (renormalise | none) and the flowing-layer ``flowing_fraction``."""

    dx: float = CG_DX
    dz: float | None = None
    boundary: str = "renormalise"
    flowing_fraction: float = FLOWING_FRACTION
    #: LAMMPS ``dump local`` contact files for dump runs (:mod:`heapflow.io.local_dump`)
    contacts: tuple = ()
    #: their column roles (``"id1,id2,fx,fy,fz,ftx,fty,ftz"``; None: by column count)
    contact_columns: str | None = None


def analyze_run_cg(rundir, kernel: str = "gauss", kernel_width: float | None = None, *,
                   source: str = "auto", window: float | None = 0.05, dumps=None,
                   dt: float | None = None, phi_bar="measured", slope_window: float = 0.05,
                   rates: str = "bulk", surface: str = "packing", progress: bool = False,
                   options: CGOptions | None = None, results_only: bool = False,
                   **overrides):
    """Coarse-grained fields of one run directory (``heapflow analyze --cg``): particles
    from ``run.h5`` snapshots (plus ``/static``) or LAMMPS dumps (``source`` auto |
    snapshots | dumps), kernel ``kernel`` of width ``kernel_width`` (m; default the
    particle diameter d), nodes and boundary per ``options`` (:class:`CGOptions`), frames
    averaged over ``window`` (s; None: every frame). ``phi_bar``, ``slope_window``,
    ``rates`` as for :func:`heapflow.analysis.fields.derive_fields`; ``overrides`` as for
    :func:`heapflow.analysis.pipeline.run_info`, and ``units`` (the LAMMPS unit style of
    dumps without ``ITEM: UNITS``). Returns the Dataset of :func:`cg_dataset`
    (with ``results_only``: the raw (results, kernel, material density, its source) that
    :func:`analyze_runs_cg` averages).
    """
    from ..io.runstore import open_run, run_file_path
    from .pipeline import find_dumps, run_info, snapshot_diameter

    units = overrides.pop("units", None)
    feed_side = overrides.pop("feed_side", "auto")

    del progress  # the CG pass has no progress bar
    if surface != "packing":
        raise HeapflowError("--cg: the surface is the CG packing-fraction surface; "
                            f"--surface {surface} is not available with --cg")
    if source not in ("auto", "snapshots", "dumps"):
        raise HeapflowError(f"--cg: source must be auto, snapshots or dumps, got {source!r}"
                            " (the sampled /fields hold no particles)")
    Kernel(kernel, kernel_width or 1.0)  # a bad kernel name fails before any reading
    rundir = Path(rundir)
    if not rundir.exists():
        raise DataFileError(f"{rundir}: run directory not found")
    opts = options or CGOptions()
    derive = {"phi_bar": phi_bar, "slope_window": slope_window, "rates": rates}
    h5 = run_file_path(rundir)
    dump_files = [Path(p) for p in dumps] if dumps else (
        find_dumps(rundir) if rundir.is_dir() else [])
    use_dumps = source == "dumps" or (source == "auto" and not h5.is_file() and dump_files)
    if use_dumps:
        if not dump_files:
            raise DataFileError(f"{rundir}: no LAMMPS dump files for --cg")
        info = run_info(rundir, **overrides)
        from .dumpset import DumpSeries
        from .surface import REFERENCE_WINDOW

        series = DumpSeries(dump_files, dt=dt, t_change=info.t_change, units=units)
        series.check_damage(-REFERENCE_WINDOW)  # a damaged frame the fits need: one line
        notes: list[str] = []
        from ..io.local_dump import contacts_in
        from .pipeline import _feed_side

        side, why = _feed_side(series, feed_side, info.width)  # as the bins find it
        # contact files given, else the dump local files beside the dumps (lammps-deck
        # --contacts writes contacts.<step>.local there)
        contacts = list(opts.contacts) or contacts_in(dump_files[0].parent)
        frames = (with_contacts(series, contacts, opts.contact_columns, series.units,
                                notes, mirror=side == "right") if contacts else series)
        info.source = f"{rundir} (LAMMPS dumps, coarse-grained)"
        out = _cg_from(rundir, frames, info, (kernel, kernel_width), window, opts, derive,
                       results_only)
        if not results_only:
            out.attrs.update(feed_side=side, feed_side_source=why)
            if series.damage_note():
                out.attrs["frame_damage"] = series.damage_note()
            if notes:
                out.attrs["contact_source"] = notes[0]
                if "contact_stress_xx" in out:
                    out.attrs["contact_stress"] = (
                        "computed from LAMMPS dump local contact forces (Weinhart et al. "
                        "2012, Eq. 15; compression positive)")
        return out
    if opts.contacts:
        raise HeapflowError("--contacts: for LAMMPS dumps; a run.h5's snapshots carry "
                            "their own contact forces")
    if feed_side == "right":
        raise HeapflowError("--feed-side right: heapflow's own runs are fed at x = 0 "
                            "(the option is for LAMMPS dumps)")
    with open_run(rundir) as run:
        if not run.has_snapshots:
            raise DataFileError(f"{run.path}: no /snapshots to coarse-grain")
        info = run_info(rundir, run=run, **overrides)
        if info.diameter is None:
            info.diameter = snapshot_diameter(run)
        info.source = f"{run.path} (/snapshots, coarse-grained)"
        t0 = info.t_change
        frames = (dataclasses.replace(f, time=f.time - t0) for f in run_store_frames(run))
        return _cg_from(rundir, frames, info, (kernel, kernel_width), window, opts, derive,
                        results_only)


def _cg_from(rundir, frames, info, kernel_spec, window, opts: CGOptions, derive: dict,
             results_only: bool = False):
    if results_only:
        return _cg_results(rundir, frames, info, kernel_spec, window, opts)
    res, kern, rho_p, rho_src = _cg_results(rundir, frames, info, kernel_spec, window, opts)
    return _cg_to_dataset(res, info, kern, rho_p, rho_src, kernel_spec, window, opts, derive)


def _cg_results(rundir, frames, info, kernel_spec, window, opts: CGOptions):
    rho_p, rho_src = _material_density(Path(rundir))
    kind, width = kernel_spec
    w = float(width) if width is not None else float(info.diameter or 0.002)
    kern = Kernel(kind, w)
    cg = CGFields(frames, info.width, info.gap, kern, density=rho_p, dx=opts.dx, dz=opts.dz,
                  window=window, boundary=opts.boundary).run()
    return cg.results, kern, rho_p, rho_src


def _cg_to_dataset(res, info, kern, rho_p, rho_src, kernel_spec, window, opts, derive):
    ds = cg_dataset(res, info, kern, density=rho_p, boundary=opts.boundary,
                    flowing_fraction=opts.flowing_fraction, **derive)
    ds.attrs["material_density_source"] = rho_src
    ds.attrs["window"] = -1.0 if window is None else float(window)
    ds.attrs["cg_width_source"] = ("given" if kernel_spec[1] is not None
                                   else "particle diameter d")
    return ds


#: Raw CG results averaged over the runs of an ensemble (the rest is re-formed).
_ENSEMBLE_SUMS = _AVERAGED + tuple(f"contact_stress_{ab}" for ab in CONTACT_COMPONENTS)


def ensemble_results(results: list, window: float | None) -> Results:
    """The mean of several runs' :class:`CGFields` results on the times they share (the
    first run's window times that every run has, within a quarter window): the sums
    (rho, phi, momentum, each run's kinetic stress, the contact stress where every run has
    it) averaged, then V = <p> / <rho> and T_g = tr<sigma^k> / (3 <rho>) re-formed."""
    ref = results[0]
    for i, r in enumerate(results[1:], 1):
        if r.x.size != ref.x.size or not np.allclose(r.x, ref.x):
            raise HeapflowError(f"--cg ensemble: run {i + 1} has other x nodes (width)")
    tol = 0.25 * (window if window else 1e-6)
    keep = [j for j, t in enumerate(ref.t)
            if all(np.min(np.abs(r.t - t)) <= tol for r in results[1:])]
    if not keep:
        raise HeapflowError("--cg ensemble: the runs share no window times")
    nz = max(r.z.size for r in results)
    out = Results()
    out["t"], out["x"] = ref.t[keep], ref.x
    out["z"] = next(r.z for r in results if r.z.size == nz)
    # each run's window index at each kept time
    rows = [[int(np.argmin(np.abs(r.t - ref.t[j]))) for j in keep] for r in results]
    for name in (n for n in _ENSEMBLE_SUMS if all(n in r for r in results)):
        acc = np.zeros((len(keep), ref.x.size, nz))
        for r, idx in zip(results, rows, strict=True):
            a = np.asarray(r[name])[idx]
            acc[:, :, :a.shape[2]] += a
        out[name] = acc / len(results)
    _form_velocity_and_temperature(out)
    out["n_frames"] = np.sum([np.asarray(r.n_frames)[idx] for r, idx in zip(results, rows,
                                                                            strict=True)],
                             axis=0)
    return out


def analyze_runs_cg(rundirs, kernel: str = "gauss", kernel_width: float | None = None,
                    **kw):
    """``heapflow analyze RUN RUN ... --cg``: the coarse-grained fields of repeated runs
    (seeds), averaged (:func:`ensemble_results`) before the surface, the flux and the
    derived fields are formed, as the binning's ensemble average does. Arguments as
    :func:`analyze_run_cg`, per run."""
    rundirs = list(rundirs)
    if len(rundirs) == 1:
        return analyze_run_cg(rundirs[0], kernel, kernel_width, **kw)
    window = kw.get("window", 0.05)
    collected = [analyze_run_cg(rd, kernel, kernel_width, results_only=True, **kw)
                 for rd in rundirs]
    res = ensemble_results([c[0] for c in collected], window)
    kern, rho_p, rho_src = collected[0][1:]
    from .pipeline import run_info

    overrides = {k: v for k, v in kw.items() if k in ("t_change", "q1", "q2", "width",
                                                      "gap", "diameter", "feed_zone_width")}
    info = run_info(Path(rundirs[0]), **overrides)
    if info.diameter is None:
        info.diameter = float(kern.width)
    info.source = f"{len(rundirs)} runs (coarse-grained, ensemble average): " + ", ".join(
        str(r) for r in rundirs)
    derive = {k: kw[k] for k in ("phi_bar", "slope_window", "rates") if k in kw}
    ds = _cg_to_dataset(res, info, kern, rho_p, rho_src, (kernel, kernel_width), window,
                        kw.get("options") or CGOptions(), derive)
    ds.attrs["n_runs"] = len(rundirs)
    return ds
