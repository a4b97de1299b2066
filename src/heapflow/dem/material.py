"""Contact parameters (the paper's DEM section: t_c = 1e-4 s, e = 0.8, mu = mu_w = 0.4)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

from .. import fixedmath
from ..errors import ConfigError

#: dt = t_c / STEPS_PER_COLLISION by default (the paper: 40 steps per binary collision).
STEPS_PER_COLLISION = 40
#: The largest accepted time step is t_c / MIN_STEPS_PER_COLLISION: coarser steps do not
#: resolve a collision.
MIN_STEPS_PER_COLLISION = 10


def default_timestep(collision_time: float) -> float:
    """The default time step (s): t_c / 40 for the binary collision time ``collision_time``
    t_c (s), as in the paper."""
    return float(collision_time) / STEPS_PER_COLLISION


def check_timestep(dt: float, collision_time: float, key: str = "dt") -> float:
    """Refuse a time step ``dt`` (s) that is not positive and finite or that exceeds
    t_c / 10 for the collision time ``collision_time`` t_c (s); ``key`` names the setting
    in the one-line :class:`~heapflow.errors.ConfigError`. Returns ``dt`` as a float."""
    dt = float(dt)
    if not (dt > 0 and math.isfinite(dt)):
        raise ConfigError(f"{key}: must be a positive time step, got {dt!r}")
    limit = float(collision_time) / MIN_STEPS_PER_COLLISION
    if dt > limit * (1 + 1e-12):
        raise ConfigError(
            f"{key}: {dt:.3g} s exceeds t_c/10 = collision_time/10 = {limit:.3g} s; "
            f"collisions would not be resolved (unstable; the paper uses t_c/"
            f"{STEPS_PER_COLLISION})"
        )
    return dt


@dataclass(frozen=True)
class Material:
    """Contact law parameters shared by all particles.

    - ``collision_time`` t_c (s): duration of every binary collision (paper: 1e-4 s).
    - ``restitution`` e: normal restitution coefficient, 0 < e <= 1 (paper: 0.8).
    - ``friction`` mu: particle-particle Coulomb friction (paper: 0.4).
    - ``friction_wall`` mu_w: particle-wall friction (paper: 0.4); a wall may override it.
    - ``restitution_wall``: e for particle-wall contacts (default: ``restitution``).
    - ``stiffness_ratio`` k_t/k_n (default 2/7, which makes the tangential and normal
      oscillation periods equal for a sphere).
    - ``tangential_damping`` gamma_t/gamma_n (default 0: the paper's tangential force is a
      linear spring with Coulomb friction, no dashpot).
    - ``density`` rho (kg/m^3): default for particles added without a mass (2500, glass).

    k_n and gamma_n are computed per contact from the pair's effective mass (see
    :mod:`heapflow.dem.contact`), so every collision has the same t_c and e whatever the
    sizes.
    """

    collision_time: float = 1e-4
    restitution: float = 0.8
    friction: float = 0.4
    friction_wall: float = 0.4
    restitution_wall: float | None = None
    stiffness_ratio: float = 2.0 / 7.0
    tangential_damping: float = 0.0
    density: float = 2500.0

    def __post_init__(self):
        def need(ok, key, val, what):
            if not ok:
                raise ConfigError(f"material.{key}: {what}, got {val!r}")

        need(self.collision_time > 0, "collision_time", self.collision_time, "must be > 0 s")
        need(0 < self.restitution <= 1, "restitution", self.restitution, "must be in (0, 1]")
        ew = self.restitution_wall
        need(ew is None or 0 < ew <= 1, "restitution_wall", ew, "must be in (0, 1]")
        need(self.friction >= 0, "friction", self.friction, "must be >= 0")
        need(self.friction_wall >= 0, "friction_wall", self.friction_wall, "must be >= 0")
        need(self.stiffness_ratio >= 0, "stiffness_ratio", self.stiffness_ratio, "must be >= 0")
        need(
            self.tangential_damping >= 0,
            "tangential_damping",
            self.tangential_damping,
            "must be >= 0",
        )
        need(self.density > 0, "density", self.density, "must be > 0 kg/m^3")
        for f in fields(self):
            v = getattr(self, f.name)
            if v is not None and not math.isfinite(v):
                raise ConfigError(f"material.{f.name}: must be finite, got {v!r}")

    @property
    def e_wall(self) -> float:
        """Particle-wall restitution."""
        return self.restitution if self.restitution_wall is None else self.restitution_wall

    @staticmethod
    def stiffness_per_mass(t_c: float, e: float) -> float:
        """k_n / m_eff = (pi^2 + ln^2 e) / t_c^2 (1/s^2)."""
        le = fixedmath.log(e)
        return (math.pi * math.pi + le * le) / (t_c * t_c)

    @staticmethod
    def damping_per_mass(t_c: float, e: float) -> float:
        """gamma_n / m_eff = -2 ln(e) / t_c (1/s)."""
        return -2.0 * fixedmath.log(e) / t_c

    def normal_stiffness(self, m_eff: float) -> float:
        """k_n (N/m) of a particle-particle contact with effective mass m_eff (kg)."""
        return m_eff * self.stiffness_per_mass(self.collision_time, self.restitution)

    def to_dict(self) -> dict:
        return asdict(self)
