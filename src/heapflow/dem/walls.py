"""Planar walls."""

from __future__ import annotations

import math

import numpy as np

from ..errors import ConfigError
from ..fixedmath import dot3


class PlaneWall:
    """A one-sided planar wall.

    - ``point`` (3) m: a point of the plane; ``normal`` (3): points into the side where the
      particles are (normalised here).
    - ``velocity`` (3) m/s: the wall translates with it (``point`` advances every step); it
      enters the relative contact velocity. Change it any time (``wall.velocity = ...``).
    - ``lo``, ``hi`` (3) m: optional bounds; a contact counts only if the contact point
      (the particle centre projected onto the plane) lies in the box [lo, hi]. Default
      unbounded. Contacts with the wall's rim are not modelled.
    - ``friction``: mu_w of this wall (default: ``Material.friction_wall``).
    - ``name``: for messages and checkpoints.

    A particle touches the wall when its centre is within one radius of the plane
    (|d| < r, d the signed distance along ``normal``); the force pushes along ``normal``.
    Each particle-wall contact has its own tangential history.
    """

    def __init__(self, point, normal, *, velocity=(0.0, 0.0, 0.0), lo=None, hi=None,
                 friction: float | None = None, name: str = ""):
        self.point = _vec3(point, "wall.point")
        n = _vec3(normal, "wall.normal")
        ln = math.sqrt(float(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]))
        if not ln > 0:
            raise ConfigError("wall.normal: must be a non-zero vector")
        self.normal = n / ln
        self.velocity = _vec3(velocity, "wall.velocity")
        self.lo = np.full(3, -np.inf) if lo is None else _vec3(lo, "wall.lo", finite=False)
        self.hi = np.full(3, np.inf) if hi is None else _vec3(hi, "wall.hi", finite=False)
        if np.any(self.lo > self.hi):
            raise ConfigError("wall.lo: must not exceed wall.hi")
        if friction is not None and not friction >= 0:
            raise ConfigError(f"wall.friction: must be >= 0, got {friction!r}")
        self.friction = friction
        self.name = name

    def distance(self, position) -> np.ndarray:
        """Signed distance (m) of points (N,3) from the plane along the normal."""
        return dot3(np.asarray(position) - self.point, self.normal)

    def __repr__(self) -> str:
        return (
            f"PlaneWall(point={self.point.tolist()}, normal={self.normal.tolist()}, "
            f"name={self.name!r})"
        )


def _vec3(v, key, finite=True) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64).reshape(-1)
    if a.shape != (3,):
        raise ConfigError(f"{key}: expected 3 numbers, got {np.shape(v)}")
    if finite and not np.all(np.isfinite(a)):
        raise ConfigError(f"{key}: non-finite value")
    if not finite and np.any(np.isnan(a)):
        raise ConfigError(f"{key}: NaN")
    return a.copy()


def box_walls(lo, hi, **kw) -> list[PlaneWall]:
    """Six inward-facing walls of the box [lo, hi] (m): x-, x+, y-, y+, z-, z+."""
    lo = _vec3(lo, "box.lo")
    hi = _vec3(hi, "box.hi")
    walls = []
    names = "xyz"
    for ax in range(3):
        n = np.zeros(3)
        n[ax] = 1.0
        walls.append(PlaneWall(lo, n, name=f"{names[ax]}-", **kw))
        walls.append(PlaneWall(hi, -n, name=f"{names[ax]}+", **kw))
    return walls
