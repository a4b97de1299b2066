"""Static-bed skipping: freeze the buried bed, drop the deep bed from the active arrays.

Below the thin flowing layer of a bounded heap the bed is static. A particle whose depth
below the local surface, h(x) - z, exceeds ``freeze_depth`` and whose speed (including
the rim speed r |omega|) is below ``rest_speed`` is frozen: the engine holds it in place,
it still exerts contact forces, it is not integrated. A frozen particle deeper than
``remove_depth`` leaves the active arrays and is kept in run.h5's ``/static`` record; the
frozen layer between the two depths (at least 2 d_max) carries the active particles. Every
particle deeper than ``force_depth`` (= remove_depth - 2 d_max) is frozen whatever its
speed: a slowly creeping particle must not sit next to a removed one, or it would fall
into the hole the removal leaves and the heap above would sink after it (a 10 cm heap
lost 2 cm of height in 0.8 s at q2 before this rule). A frozen particle that comes within
``freeze_depth / 2`` of the surface (the surface never goes down in a bounded heap, but a
large avalanche might) is released again.
"""

from __future__ import annotations

import numpy as np

from .sampling import local_surface


def classify_static_bed(position, velocity, angular_velocity, radius, frozen, x_bins,
                        surface, freeze_depth, remove_depth, rest_speed, force_depth=None):
    """Masks (freeze, release, remove) over the live particles.

    ``position``/``velocity``/``angular_velocity`` (N,3) SI, ``radius`` (N) m, ``frozen``
    (N) bool; the surface h (m) on bin centres ``x_bins`` (NaN bins interpolated);
    depths in m, ``rest_speed`` in m/s. ``freeze``: not frozen, and deep and at rest or
    deeper than ``force_depth`` (default: remove_depth); ``release``: frozen and shallower
    than freeze_depth/2; ``remove``: frozen and deeper than remove_depth.
    """
    if force_depth is None:
        force_depth = remove_depth
    if not np.isfinite(surface).any():
        z = np.zeros(position.shape[0], dtype=bool)
        return z, z, z
    depth = local_surface(position[:, 0], x_bins, surface) - position[:, 2]
    speed = np.sqrt((velocity**2).sum(axis=1))
    spin = radius * np.sqrt((angular_velocity**2).sum(axis=1))
    resting = (speed < rest_speed) & (spin < rest_speed)
    freeze = ~frozen & (((depth > freeze_depth) & resting) | (depth > force_depth))
    release = frozen & (depth < 0.5 * freeze_depth)
    remove = frozen & (depth > remove_depth)
    return freeze, release, remove


def classify_with_config(cfg, position, velocity, angular_velocity, radius, frozen, x_bins,
                         surface):
    """:func:`classify_static_bed` with a resolved heap config's depths and rest speed and
    the forced-freeze depth remove_depth - 2 d_max (at least freeze_depth); the one rule
    both engines' runners apply."""
    sb = cfg.static_bed
    force = max(sb.freeze_depth, cfg.remove_depth - 2 * cfg.particles.d_max)
    return classify_static_bed(position, velocity, angular_velocity, radius, frozen, x_bins,
                               surface, sb.freeze_depth, cfg.remove_depth, sb.rest_speed,
                               force)
