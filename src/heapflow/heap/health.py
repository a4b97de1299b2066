"""Health checks of a heap run at every sample: lost particles, speeds and overlaps.

A particle is *lost* when its position or velocity is not finite, or when its centre is
outside the box by more than its radius (it went through a wall). What a lost particle
does to the run is ``run.lost`` (as LAMMPS's ``thermo_modify lost``): ``error`` stops the
run with one line naming the step, the particle and the quantity; ``warn`` and ``ignore``
remove it (counted, and logged with ``warn``). The largest speed (m/s) and the largest
overlap relative to the smaller radius are tracked over the run and reported at its end.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np


@dataclass
class LostParticles:
    """Rows of the lost particles in the gathered arrays and why each is lost."""

    rows: np.ndarray
    reasons: list[str]


def lost_particles(ids, position, velocity, radius, box) -> LostParticles:
    """The lost particles among gathered arrays (id order): non-finite position or
    velocity, or a centre more than its radius outside the box (W, T, H) in m."""
    box = np.asarray(box, dtype=float)
    bad_pos = ~np.isfinite(position).all(axis=1)
    bad_vel = ~np.isfinite(velocity).all(axis=1) & ~bad_pos
    with np.errstate(invalid="ignore"):
        r = radius[:, None]
        outside = (((position < -r) | (position > box[None, :] + r)).any(axis=1)
                   & ~bad_pos & ~bad_vel)
    rows = np.flatnonzero(bad_pos | bad_vel | outside)
    reasons = []
    for i in rows:
        p, v = position[i], velocity[i]
        if bad_pos[i]:
            reasons.append(f"particle {int(ids[i])}: position is not finite ({_vec(p)} m)")
        elif bad_vel[i]:
            reasons.append(f"particle {int(ids[i])}: velocity is not finite ({_vec(v)} m/s)")
        else:
            reasons.append(f"particle {int(ids[i])}: left the box (W, T, H = {_vec(box)} m) "
                           f"at {_vec(p)} m, velocity {_vec(v)} m/s")
    return LostParticles(rows, reasons)


def largest_speed(velocity) -> float:
    """The largest particle speed (m/s); 0 for no particles."""
    if not len(velocity):
        return 0.0
    return float(np.sqrt((velocity**2).sum(axis=1)).max())


def largest_overlap(position, radius) -> float:
    """The largest overlap of two particles, r_i + r_j - |x_i - x_j|, relative to the
    smaller of the two radii (0 when none touch)."""
    from scipy.spatial import cKDTree

    if len(radius) < 2:
        return 0.0
    tree = cKDTree(position)
    pairs = tree.query_pairs(2.0 * float(radius.max()), output_type="ndarray")
    if not pairs.size:
        return 0.0
    i, j = pairs[:, 0], pairs[:, 1]
    dist = np.sqrt(((position[i] - position[j]) ** 2).sum(axis=1))
    rel = (radius[i] + radius[j] - dist) / np.minimum(radius[i], radius[j])
    return float(max(rel.max(), 0.0))


def _vec(v) -> str:
    return "(" + ", ".join(f"{float(c):.4g}" for c in v) + ")"


#: The largest overlap (relative to the smaller radius) above which a run is warned
#: about: 10 % of a radius, 5 % of a diameter. The paper's contacts (t_c = 1e-4 s) keep a
#: 2 m/s impact near 6 % of a radius; far softer contacts make another granular material.
OVERLAP_WARNING = 0.10


def overlap_warning(overlap: float, t: float | None = None) -> str:
    """The warning for a largest overlap ``overlap`` (fraction of the smaller radius)."""
    when = f" at t = {t:.4g} s" if t is not None and math.isfinite(t) else ""
    return (f"the largest overlap reached {100 * overlap:.3g} % of a radius{when}, above "
            f"{100 * OVERLAP_WARNING:.0f} %: the contacts are too soft for these impacts "
            "(contact.collision_time); the grains are not the paper's near-rigid spheres")


def run_health_notes(attrs: dict) -> list[str]:
    """Warnings from a run file's health attributes (``n_lost``, ``max_overlap``, the
    particle count ``inserted_count``): lost particles and overlaps past
    :data:`OVERLAP_WARNING`; [] when all is well or the file does not say."""
    out = []
    lost = int(attrs.get("n_lost", 0) or 0)
    if lost:
        try:
            policy = json.loads(attrs.get("config", "{}")).get("run", {}).get("lost", "?")
        except (TypeError, ValueError):
            policy = "?"
        out.append(f"warning: {lost} particle(s) were lost from the box during the run "
                   f"(run.lost = {policy!r}); the fields and snapshots miss them")
    ovl = float(attrs.get("max_overlap", 0.0) or 0.0)
    if ovl > OVERLAP_WARNING:
        out.append("warning: " + overlap_warning(ovl))
    return out
