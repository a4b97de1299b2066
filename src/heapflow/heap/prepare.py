"""Heap preparation: a packed heap with the q1 steady-state surface, built directly.

The particles sit on a face-centred cubic lattice of spacing a = d_max whose close-packed
planes are vertical (parallel to the front and back walls) and stacked across the gap
(A, B, A, ... at 0.816 a), each particle displaced at random by at most (a - d)/2, so that
no two particles and no particle and wall overlap. The solid fraction is about
0.74 <d^3> / d_max^3 = 0.56 for d = 2 mm +- 10 %, close to phi_bar = 0.58, so the heap
hardly compacts while it settles. Every site whose sphere lies below the surface

    h(x) = h_end + (W - x) tan(alpha_1)

is filled: a plane from the endwall (height h_end) up to the left wall at the expected
steady-state angle alpha_1. Or, with ``preparation.surface`` naming a measured steady q1
surface (a run, or a table of x and h), that profile's shape, shifted to h_end at the
endwall (:func:`steady_profile`): the heap then starts with the impact zone, the slope
changes along x and the flattened top that the feed will keep, instead of relaxing
towards them at q1.

The lattice is looser than a random heap (gap-averaged, with the wall gaps, about 0.50
against phi_bar = 0.58) and it does not survive: during the settling the ordered packing
collapses into a random one and the surface sinks by about 1 - phi_lattice/phi_bar. So the
lattice is filled up to h(x) / c with c = phi_lattice / phi_bar (:func:`lattice_fraction`),
which lands the settled surface on h(x) within about a millimetre (the bottom rows stay
ordered and compact less, the top compacts a little more).
"""

from __future__ import annotations

import math

import numpy as np

from ..fixedmath import cube, tan_degrees, uniform_in_ball
from ..io.rundir import RUN_FILE, RunDir


def lattice_fraction(gap, d_mean, polydispersity) -> float:
    """Gap-averaged solid fraction of the lattice: 0.74 <d^3>/a^3 times the share of the
    gap the lattice planes fill (n_planes * 0.816 a / T)."""
    a = d_mean * (1.0 + polydispersity)
    dy = a * math.sqrt(2.0 / 3.0)
    n_planes = int(math.floor((gap - a) / dy)) + 1
    # <d^3> of d uniform in d (1 +- p)
    mean_d3 = cube(d_mean) * (1 + polydispersity * polydispersity)
    return math.pi / (3 * math.sqrt(2)) * mean_d3 / cube(a) * n_planes * dy / gap


def packed_heap(width, gap, d_mean, polydispersity, angle_deg, base_height, rng,
                compaction: float = 1.0, profile=None):
    """Positions (N,3) and radii (N) (m) of the packed heap described in the module doc.

    ``width`` W, ``gap`` T, ``d_mean`` and ``polydispersity`` (d uniform in d (1 +- p)),
    ``angle_deg`` alpha_1 (deg), ``base_height`` h_end (m), ``rng`` a numpy Generator;
    the lattice is filled up to h(x) / ``compaction`` (1: exactly h(x)). ``profile``
    (x (m), h (m)), if given, replaces the plane: h(x) = base_height + h_p(x) - h_p(W),
    h_p interpolated linearly (held flat beyond its first and last points).
    """
    a = d_mean * (1.0 + polydispersity)
    dz = a * math.sqrt(3.0) / 2.0  # row spacing inside a close-packed plane
    dy = a * math.sqrt(2.0 / 3.0)  # plane spacing across the gap
    n_planes = int(math.floor((gap - a) / dy)) + 1
    if n_planes < 1:
        return np.zeros((0, 3)), np.zeros(0)
    y0 = 0.5 * (gap - (n_planes - 1) * dy)
    tan_a = tan_degrees(angle_deg)
    if profile is None:
        def surface_height(x):
            return base_height + (width - x) * tan_a
    else:
        px, ph = (np.asarray(v, dtype=np.float64) for v in profile)
        h_end = float(np.interp(width, px, ph))

        def surface_height(x):
            return base_height + np.interp(x, px, ph) - h_end
    h_max = float(np.max(surface_height(np.linspace(0.0, width, 513)))) / compaction
    n_rows = int(math.floor((h_max - a / 2) / dz)) + 2
    pts = []
    for k in range(n_planes):
        y = y0 + k * dy
        # plane B is shifted by half a spacing in x and a third of a row in z
        sx = 0.5 * a if k % 2 else 0.0
        sz = dz / 3.0 if k % 2 else 0.0
        for j in range(n_rows):
            z = a / 2 + sz + j * dz
            ox = 0.5 * a if j % 2 else 0.0
            xs = a / 2 + ((ox + sx) % a) + a * np.arange(int(width / a) + 1)
            xs = xs[xs <= width - a / 2]
            zs = np.full(xs.shape, z)
            pts.append(np.column_stack([xs, np.full(xs.shape, y), zs]))
    sites = np.concatenate(pts) if pts else np.zeros((0, 3))
    surface = surface_height(sites[:, 0]) / compaction
    sites = sites[sites[:, 2] + a / 2 <= surface]
    # deterministic order: by z, then x, then y
    order = np.lexsort((sites[:, 1], sites[:, 0], sites[:, 2]))
    sites = sites[order]
    n = sites.shape[0]
    d = d_mean * rng.uniform(1 - polydispersity, 1 + polydispersity, n)
    # a random displacement uniform inside a ball of radius (a - d)/2 (by rejection: no
    # cube root, whose bits depend on the processor, see heapflow.fixedmath)
    pos = sites + uniform_in_ball(rng, n) * (0.5 * (a - d))[:, None]
    return pos, 0.5 * d


#: The measured q1 steady surface shipped with the package (W = 0.3 m, q1 = 11 cm^2/s,
#: the paper's particles): the last 0.5 s before the change of the run in data/heap_medium.
SHIPPED_PROFILE = "shipped"


def _run_surface(path, key, window):
    """(x, h, W) of the sampled surface of a run file, averaged over the last ``window``
    seconds up to t = 0."""
    import h5py

    from ..errors import ConfigError

    try:
        with h5py.File(path, "r") as f:
            t = f["fields/t"][:]
            h = f["fields/surface_height"][:].astype(np.float64)
            x = f["fields/x_surface"][:]
            w_src = float(f.attrs["width"])
    except (OSError, KeyError) as exc:
        raise ConfigError(f"{key}: {str(path)!r} has no sampled surface ({exc})") from None
    before = t <= 0.0
    if not np.any(before):
        raise ConfigError(f"{key}: {str(path)!r} has no sampled surface before t = 0")
    sel = before & (t > float(t[before].max()) - window)
    hp = np.nanmean(h[sel], axis=0)
    ok = np.isfinite(hp)
    return x[ok], hp[ok], w_src


def steady_profile(source, width: float, window: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """(x, h) (m) of a measured steady surface for ``preparation.surface``.

    ``source``: ``"shipped"`` (the package's 30 cm run), a run directory or run.h5 with
    sampled fields (the surface averaged over the last ``window`` seconds up to t = 0), or
    a text table with two columns x and h in metres (``#`` comments, commas or spaces).
    Raises ConfigError naming ``preparation.surface`` when the source cannot be read or was
    measured on another width."""
    from pathlib import Path

    from ..errors import ConfigError

    key = "preparation.surface"
    if source == SHIPPED_PROFILE:
        path = Path(__file__).resolve().parent.parent / "data" / "heap_medium" / RUN_FILE
    else:
        path = Path(source)
    if path.is_dir():
        path = RunDir(path).run_file
    if not path.exists():
        raise ConfigError(f"{key}: no such file {str(path)!r}")
    if path.suffix == ".h5":
        x, hp, w_src = _run_surface(path, key, window)
    else:
        try:
            tab = np.loadtxt(path, comments="#", delimiter="," if path.suffix == ".csv" else None,
                             ndmin=2)  # fmt: skip
        except ValueError as exc:
            raise ConfigError(f"{key}: cannot read {str(path)!r} as x, h columns ({exc})") from None
        if tab.shape[1] < 2 or tab.shape[0] < 2:
            raise ConfigError(f"{key}: {str(path)!r} needs two columns x and h (m)")
        x, hp = tab[:, 0], tab[:, 1]
        w_src = float(x.max())
        if not np.all(np.diff(x) > 0):
            raise ConfigError(f"{key}: x in {str(path)!r} must increase")
    if x.size < 2:
        raise ConfigError(f"{key}: {str(path)!r} holds fewer than two surface points")
    if abs(w_src - width) > 0.02 * width:
        raise ConfigError(f"{key}: the profile spans W = {w_src:.4g} m, the heap "
                          f"geometry.width = {width:.4g} m")  # fmt: skip
    return x, hp
