"""Heap preparation: a packed heap with the q1 steady-state surface, built directly.

The particles sit on a face-centred cubic lattice of spacing a = d_max whose close-packed
planes are vertical (parallel to the front and back walls) and stacked across the gap
(A, B, A, ... at 0.816 a), each particle displaced at random by at most (a - d)/2, so that
no two particles and no particle and wall overlap. The solid fraction is about
0.74 <d^3> / d_max^3 = 0.56 for d = 2 mm +- 10 %, close to phi_bar = 0.58, so the heap
hardly compacts while it settles. Every site whose sphere lies below the surface

    h(x) = h_end + (W - x) tan(alpha_1)

is filled: a plane from the endwall (height h_end) up to the left wall at the expected
steady-state angle alpha_1.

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


def lattice_fraction(gap, d_mean, polydispersity) -> float:
    """Gap-averaged solid fraction of the lattice: 0.74 <d^3>/a^3 times the share of the
    gap the lattice planes fill (n_planes * 0.816 a / T)."""
    a = d_mean * (1.0 + polydispersity)
    dy = a * math.sqrt(2.0 / 3.0)
    n_planes = int(math.floor((gap - a) / dy)) + 1
    mean_d3 = d_mean**3 * (1 + polydispersity**2)  # <d^3> of d uniform in d (1 +- p)
    return math.pi / (3 * math.sqrt(2)) * mean_d3 / a**3 * n_planes * dy / gap


def packed_heap(width, gap, d_mean, polydispersity, angle_deg, base_height, rng,
                compaction: float = 1.0):
    """Positions (N,3) and radii (N) (m) of the packed heap described in the module doc.

    ``width`` W, ``gap`` T, ``d_mean`` and ``polydispersity`` (d uniform in d (1 +- p)),
    ``angle_deg`` alpha_1 (deg), ``base_height`` h_end (m), ``rng`` a numpy Generator;
    the lattice is filled up to h(x) / ``compaction`` (1: exactly h(x)).
    """
    a = d_mean * (1.0 + polydispersity)
    dz = a * math.sqrt(3.0) / 2.0  # row spacing inside a close-packed plane
    dy = a * math.sqrt(2.0 / 3.0)  # plane spacing across the gap
    n_planes = int(math.floor((gap - a) / dy)) + 1
    if n_planes < 1:
        return np.zeros((0, 3)), np.zeros(0)
    y0 = 0.5 * (gap - (n_planes - 1) * dy)
    tan_a = math.tan(math.radians(angle_deg))
    h_max = (base_height + width * tan_a) / compaction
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
    surface = (base_height + (width - sites[:, 0]) * tan_a) / compaction
    sites = sites[sites[:, 2] + a / 2 <= surface]
    # deterministic order: by z, then x, then y
    order = np.lexsort((sites[:, 1], sites[:, 0], sites[:, 2]))
    sites = sites[order]
    n = sites.shape[0]
    d = d_mean * rng.uniform(1 - polydispersity, 1 + polydispersity, n)
    # a random displacement inside a ball of radius (a - d)/2
    direction = rng.normal(size=(n, 3))
    direction /= np.linalg.norm(direction, axis=1)[:, None]
    dist = 0.5 * (a - d) * rng.random(n) ** (1.0 / 3.0)
    pos = sites + direction * dist[:, None]
    return pos, 0.5 * d
