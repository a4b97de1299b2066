"""The particle state: structure of arrays with managed capacity."""

from __future__ import annotations

import math

import numpy as np

from ..errors import ConfigError
from ..fixedmath import cube, dot3

#: Largest particle id: pair keys pack two ids into one int64 (id_a * 2^32 + id_b).
MAX_ID = 2**31 - 1

_VEC = ("position", "velocity", "angular_velocity", "acceleration", "angular_acceleration")
_SCAL = ("radius", "mass", "inertia")


class State:
    """Spheres as a structure of arrays (float64, SI), with spare capacity.

    The public attributes are views of the first ``n`` (live) rows:

    - ``position (n,3)`` m, ``velocity (n,3)`` m/s, ``angular_velocity (n,3)`` rad/s
    - ``radius (n)`` m, ``mass (n)`` kg, ``inertia (n)`` kg m^2 (I = 2/5 m r^2)
    - ``ids (n)`` int64, unique and persistent (never reused)
    - ``frozen (n)`` bool: held in place, still exert contact forces, not integrated
    - ``acceleration (n,3)``, ``angular_acceleration (n,3)``: from the last force
      evaluation (part of the dynamic state: the next step uses them)

    Writing into the views changes the state. Rows move when particles are removed or
    re-sorted for locality, so identify particles by ``ids``, never by row. Adding and
    removing particles goes through the :class:`~heapflow.dem.Simulation`.
    """

    def __init__(self, capacity: int = 0):
        cap = max(int(capacity), 16)
        self.n = 0
        self.next_id = 0
        self._alloc(cap)

    def _alloc(self, cap: int) -> None:
        self.capacity = cap
        for name in _VEC:
            setattr(self, "_" + name, np.zeros((cap, 3)))
        for name in _SCAL:
            setattr(self, "_" + name, np.zeros(cap))
        self._ids = np.zeros(cap, dtype=np.int64)
        self._frozen = np.zeros(cap, dtype=np.bool_)

    # --- construction -------------------------------------------------------------------
    @classmethod
    def from_arrays(
        cls,
        position,
        radius,
        *,
        density: float | None = None,
        mass=None,
        velocity=None,
        angular_velocity=None,
        frozen=None,
        ids=None,
    ) -> State:
        """A state holding the given spheres.

        position (N,3) m; radius (N) or scalar m; either ``density`` (kg/m^3) or ``mass``
        (N or scalar, kg); velocity, angular_velocity (N,3) m/s, rad/s (default 0);
        frozen (N) bool; ids (N) int64 (default 0..N-1)."""
        st = cls(capacity=len(np.atleast_2d(position)))
        st.append(
            position,
            radius,
            density=density,
            mass=mass,
            velocity=velocity,
            angular_velocity=angular_velocity,
            frozen=frozen,
            ids=ids,
        )
        return st

    def append(
        self,
        position,
        radius,
        *,
        density: float | None = None,
        mass=None,
        velocity=None,
        angular_velocity=None,
        frozen=None,
        ids=None,
    ) -> np.ndarray:
        """Append spheres (see :meth:`from_arrays`); returns their ids. Prefer
        ``Simulation.add_particles`` once a simulation owns the state."""
        pos = np.asarray(position, dtype=np.float64)
        if pos.ndim == 1 and pos.shape == (3,):
            pos = pos[None, :]
        if pos.ndim != 2 or pos.shape[1] != 3:
            raise ConfigError(f"position: expected shape (N, 3), got {pos.shape}")
        m = pos.shape[0]
        if not np.all(np.isfinite(pos)):
            raise ConfigError("position: non-finite value")
        rad = np.broadcast_to(np.asarray(radius, dtype=np.float64), (m,)).copy()
        if np.any(~(rad > 0)) or not np.all(np.isfinite(rad)):
            raise ConfigError("radius: every radius must be positive and finite")
        vol = 4.0 / 3.0 * math.pi * cube(rad)
        if mass is not None:
            ms = np.broadcast_to(np.asarray(mass, dtype=np.float64), (m,)).copy()
        elif density is not None:
            if not density > 0:
                raise ConfigError(f"density: must be positive, got {density}")
            ms = density * vol
        else:
            raise ConfigError("add particles: give a density or a mass")
        if np.any(~(ms > 0)) or not np.all(np.isfinite(ms)):
            raise ConfigError("mass: every mass must be positive and finite")

        def vec(v, key):
            if v is None:
                return np.zeros((m, 3))
            a = np.broadcast_to(np.asarray(v, dtype=np.float64), (m, 3)).copy()
            if not np.all(np.isfinite(a)):
                raise ConfigError(f"{key}: non-finite value")
            return a

        vel = vec(velocity, "velocity")
        om = vec(angular_velocity, "angular_velocity")
        fr = (
            np.zeros(m, dtype=np.bool_)
            if frozen is None
            else np.broadcast_to(np.asarray(frozen, dtype=np.bool_), (m,)).copy()
        )
        if ids is None:
            new_ids = np.arange(self.next_id, self.next_id + m, dtype=np.int64)
        else:
            new_ids = np.asarray(ids, dtype=np.int64).reshape(m)
            if len(np.unique(new_ids)) != m or np.isin(new_ids, self.ids).any():
                raise ConfigError("ids: must be unique")
            if m and new_ids.min() < 0:
                raise ConfigError("ids: must be non-negative")
        if m and new_ids.max() > MAX_ID:
            raise ConfigError(f"ids: exceed the largest supported id {MAX_ID}")
        self.reserve(self.n + m)
        s = slice(self.n, self.n + m)
        self._position[s] = pos
        self._velocity[s] = vel
        self._angular_velocity[s] = om
        self._acceleration[s] = 0.0
        self._angular_acceleration[s] = 0.0
        self._radius[s] = rad
        self._mass[s] = ms
        self._inertia[s] = 0.4 * ms * rad**2
        self._ids[s] = new_ids
        self._frozen[s] = fr
        if fr.any():
            self._velocity[s][fr] = 0.0
            self._angular_velocity[s][fr] = 0.0
        self.n += m
        if m:
            self.next_id = max(self.next_id, int(new_ids.max()) + 1)
        return new_ids

    def reserve(self, capacity: int) -> None:
        """Grow the arrays (by at least 1.5x) so that ``capacity`` particles fit."""
        if capacity <= self.capacity:
            return
        cap = max(int(capacity), int(1.5 * self.capacity) + 1)
        old = {name: getattr(self, "_" + name) for name in (*_VEC, *_SCAL, "ids", "frozen")}
        self._alloc(cap)
        for name, arr in old.items():
            getattr(self, "_" + name)[: self.n] = arr[: self.n]

    # --- views --------------------------------------------------------------------------
    position = property(lambda s: s._position[: s.n], doc="(n,3) positions, m")
    velocity = property(lambda s: s._velocity[: s.n], doc="(n,3) velocities, m/s")
    angular_velocity = property(
        lambda s: s._angular_velocity[: s.n], doc="(n,3) angular velocities, rad/s"
    )
    acceleration = property(lambda s: s._acceleration[: s.n], doc="(n,3) m/s^2")
    angular_acceleration = property(lambda s: s._angular_acceleration[: s.n], doc="rad/s^2")
    radius = property(lambda s: s._radius[: s.n], doc="(n) radii, m")
    mass = property(lambda s: s._mass[: s.n], doc="(n) masses, kg")
    inertia = property(lambda s: s._inertia[: s.n], doc="(n) moments of inertia, kg m^2")
    ids = property(lambda s: s._ids[: s.n], doc="(n) persistent particle ids")
    frozen = property(lambda s: s._frozen[: s.n], doc="(n) frozen flags")

    # --- bookkeeping used by the simulation ---------------------------------------------
    def rows_of(self, ids) -> np.ndarray:
        """Row indices of the given ids (ConfigError if one is not live)."""
        ids = np.asarray(ids, dtype=np.int64).reshape(-1)
        order = np.argsort(self.ids, kind="stable")
        sid = self.ids[order]
        i = np.searchsorted(sid, ids)
        i = np.minimum(i, max(self.n - 1, 0))
        if self.n == 0 or np.any(sid[i] != ids):
            missing = ids[(self.n == 0) | (sid[i] != ids)] if self.n else ids
            raise ConfigError(f"ids: no live particle with id {int(missing[0])}")
        return order[i]

    def _permute(self, perm: np.ndarray) -> None:
        """Reorder the live rows: new row r is old row perm[r]."""
        for name in (*_VEC, *_SCAL, "ids", "frozen"):
            arr = getattr(self, "_" + name)
            arr[: self.n] = arr[: self.n][perm]

    def _keep(self, keep: np.ndarray) -> None:
        """Keep only the live rows where keep is True (stable compaction)."""
        m = int(keep.sum())
        for name in (*_VEC, *_SCAL, "ids", "frozen"):
            arr = getattr(self, "_" + name)
            arr[:m] = arr[: self.n][keep]
        self.n = m

    def kinetic_energy(self) -> float:
        """Translational plus rotational kinetic energy of the live particles (J)."""
        v2 = dot3(self.velocity, self.velocity)
        w2 = dot3(self.angular_velocity, self.angular_velocity)
        return float(0.5 * np.sum(self.mass * v2) + 0.5 * np.sum(self.inertia * w2))

    def momentum(self) -> np.ndarray:
        """Total linear momentum (kg m/s)."""
        return (self.mass[:, None] * self.velocity).sum(axis=0)

    def copy(self) -> State:
        """An independent copy."""
        st = State(capacity=self.capacity)
        for name in (*_VEC, *_SCAL, "ids", "frozen"):
            getattr(st, "_" + name)[:] = getattr(self, "_" + name)
        st.n = self.n
        st.next_id = self.next_id
        return st

    def __len__(self) -> int:
        return self.n

    def __repr__(self) -> str:
        return f"State(n={self.n}, capacity={self.capacity}, frozen={int(self.frozen.sum())})"
