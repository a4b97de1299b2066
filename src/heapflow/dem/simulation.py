"""The Simulation: owns a State, walls, the contact law and the neighbour list, advances
time, runs operations on triggers, saves and restores its whole state."""

from __future__ import annotations

import contextlib
import math
import time as _time

import numba
import numpy as np

from ..errors import ConfigError
from ..fixedmath import dot3
from ..units import STANDARD_GRAVITY
from . import kernels as K
from .material import Material
from .state import State
from .triggers import Operation
from .walls import PlaneWall

_PARTICLE_KEYS = (
    "position",
    "velocity",
    "angular_velocity",
    "acceleration",
    "angular_acceleration",
    "radius",
    "mass",
    "inertia",
    "ids",
    "frozen",
)

#: Version of the checkpoint array layout.
CHECKPOINT_VERSION = 1


class Simulation:
    """Advance a :class:`State` in time with the spring-dashpot contact law.

    Parameters
    ----------
    state : State
        The particles (owned and modified by the simulation from now on).
    material : Material
        Contact parameters (default: the paper's).
    walls : sequence of PlaneWall
    dt : float, optional
        Time step (s); default t_c/40 (paper). A step above t_c/10 is refused.
    gravity : 3 floats
        Gravitational acceleration (m/s^2), default (0, 0, -g) with
        g = :data:`heapflow.units.STANDARD_GRAVITY` (z up).
    skin : float, optional
        Verlet-list skin (m); default 0.2 x the largest diameter at the first build. The
        list is rebuilt when a particle has moved more than skin/2 since the last build.
    sort_every : int
        Re-sort particles along the cell grid every this many list builds (locality).
    operations : sequence of Operation

    Results do not depend on ``skin``, ``sort_every`` or the number of threads: runs that
    differ only in those are bitwise identical.
    """

    def __init__(
        self,
        state: State,
        material: Material | None = None,
        walls=(),
        dt: float | None = None,
        gravity=(0.0, 0.0, -STANDARD_GRAVITY),
        *,
        skin: float | None = None,
        sort_every: int = 10,
        operations=(),
    ):
        self.state = state
        self.material = material if material is not None else Material()
        t_c = self.material.collision_time
        if dt is None:
            dt = t_c / 40.0
        dt = float(dt)
        if not (dt > 0 and math.isfinite(dt)):
            raise ConfigError(f"dt: must be a positive time step, got {dt!r}")
        if dt > t_c / 10.0 * (1 + 1e-12):
            raise ConfigError(
                f"dt: {dt:g} s exceeds t_c/10 = {t_c / 10:g} s (t_c = collision_time); "
                "collisions would not be resolved (the paper uses t_c/40)"
            )
        self.dt = dt
        g = np.asarray(gravity, dtype=np.float64).reshape(-1)
        if g.shape != (3,) or not np.all(np.isfinite(g)):
            raise ConfigError(f"gravity: expected 3 finite numbers, got {gravity!r}")
        self.gravity = g
        if skin is not None and not skin > 0:
            raise ConfigError(f"skin: must be > 0 m, got {skin!r}")
        self.skin = None if skin is None else float(skin)
        if int(sort_every) < 1:
            raise ConfigError(f"sort_every: must be >= 1, got {sort_every!r}")
        self.sort_every = int(sort_every)
        self.walls: list[PlaneWall] = []
        self.time = 0.0
        self.step = 0
        self._t0 = 0.0  # time = _t0 + (step - _s0) dt (no accumulated rounding)
        self._s0 = 0
        self.operations: list[Operation] = []
        self._stop = False
        self.n_builds = 0
        self.steps_per_second = float("nan")
        # neighbour list
        self._pair_cap = 0
        self._alloc_pairs(max(4 * state.n, 64))
        self.npairs = 0
        self._first_start = np.zeros(1, dtype=np.int64)
        self._seg_start = np.zeros(1, dtype=np.int64)
        self._rev_pairs = np.zeros(0, dtype=np.int64)
        self._cell_of = np.zeros(0, dtype=np.int64)
        self._cell_start = np.zeros(1, dtype=np.int64)
        self._cell_items = np.zeros(0, dtype=np.int64)
        self._kmax = 0  # scratch row length of the one-search build (0: count, then fill)
        self._scratch = np.zeros(0, dtype=np.int64)
        self._dims = np.ones(3, dtype=np.int64)
        self._lo = np.zeros(3)
        self._inv_cell = 1.0
        self._whist = np.zeros((state.capacity, 0, 4))
        self._wmask = np.zeros(state.capacity, dtype=np.int64)
        self._pos0 = np.zeros((state.capacity, 3))
        self._disp2 = np.zeros(state.capacity)
        self._rec = np.zeros((state.capacity, K.REC_WIDTH))
        self._pending_history = None  # (sorted keys, histories) to carry at next build
        self._saved_forces = None  # (step, keys, forces) of the list a rebuild replaced
        self._dirty = True
        for w in walls:
            self.add_wall(w)
        for op in operations:
            self.add(op)

    # ------------------------------------------------------------------------------------
    # configuration
    def add_wall(self, wall: PlaneWall) -> PlaneWall:
        """Add a wall (its contacts start with no history)."""
        if not isinstance(wall, PlaneWall):
            raise ConfigError(f"walls: expected a PlaneWall, got {type(wall).__name__}")
        if len(self.walls) >= 63:
            raise ConfigError("walls: at most 63 walls")
        self.walls.append(wall)
        nw = len(self.walls)
        wh = np.zeros((self._whist.shape[0], nw, 4))
        wh[:, : nw - 1] = self._whist
        self._whist = wh
        return wall

    def add(self, op: Operation) -> Operation:
        """Append an operation (runs after each step where its trigger is true)."""
        if not isinstance(op, Operation):
            raise ConfigError(f"operations: expected an Operation, got {type(op).__name__}")
        self.operations.append(op)
        op.attach(self)
        return op

    def stop(self) -> None:
        """Ask :meth:`run` to return after the current step's operations."""
        self._stop = True

    def invalidate(self) -> None:
        """Call after writing radii or frozen flags directly into the state arrays (or after
        moving particles by more than half the skin while bypassing the simulation): the
        neighbour list is rebuilt before the next step."""
        self._dirty = True

    # ------------------------------------------------------------------------------------
    # particles
    def _sync_capacity(self) -> None:
        cap = self.state.capacity
        if self._pos0.shape[0] != cap:
            n = min(self._pos0.shape[0], cap)
            p0 = np.zeros((cap, 3))
            p0[:n] = self._pos0[:n]
            self._pos0 = p0
            self._disp2 = np.zeros(cap)
            self._rec = np.zeros((cap, K.REC_WIDTH))
            wh = np.zeros((cap, len(self.walls), 4))
            wh[:n] = self._whist[:n]
            self._whist = wh
            wm = np.zeros(cap, dtype=np.int64)
            wm[:n] = self._wmask[:n]
            self._wmask = wm

    def add_particles(
        self,
        position,
        radius,
        *,
        velocity=None,
        angular_velocity=None,
        density: float | None = None,
        mass=None,
        frozen=None,
        ids=None,
    ) -> np.ndarray:
        """Add spheres; returns their new ids (int64).

        position (M,3) m, radius (M or scalar) m, velocity (M,3) m/s, angular_velocity
        (M,3) rad/s, density kg/m^3 (default ``material.density``) or mass (kg), frozen
        (bool), ids (M) int64 (default: following every id given so far; given ids must
        be new). The engine does not check overlaps with existing particles: use
        :meth:`overlaps` first. New free particles start with a = g."""
        if mass is None and density is None:
            density = self.material.density
        st = self.state
        n0 = st.n
        ids = st.append(
            position,
            radius,
            density=density,
            mass=mass,
            velocity=velocity,
            angular_velocity=angular_velocity,
            frozen=frozen,
            ids=ids,
        )
        self._sync_capacity()
        s = slice(n0, st.n)
        fr = st._frozen[s]
        st._acceleration[s] = np.where(fr[:, None], 0.0, self.gravity[None, :])
        self._whist[s] = 0.0
        self._wmask[s] = 0
        self._dirty = True
        return ids

    def _rows(self, mask_or_ids) -> np.ndarray:
        sel = np.asarray(mask_or_ids)
        if sel.dtype == np.bool_:
            if sel.shape != (self.state.n,):
                raise ConfigError(
                    f"particle mask: expected shape ({self.state.n},), got {sel.shape}"
                )
            return np.flatnonzero(sel)
        return self.state.rows_of(sel)

    def remove_particles(self, mask_or_ids) -> int:
        """Remove particles given by a boolean mask over the live rows or by ids; returns
        how many were removed. Their contacts' history is dropped."""
        rows = self._rows(mask_or_ids)
        if rows.size == 0:
            return 0
        keep = np.ones(self.state.n, dtype=np.bool_)
        keep[rows] = False
        n = self.state.n
        m = int(keep.sum())
        self._whist[:m] = self._whist[:n][keep]
        self._wmask[:m] = self._wmask[:n][keep]
        self._pos0[:m] = self._pos0[:n][keep]
        self.state._keep(keep)
        self._dirty = True
        return n - m

    def freeze(self, mask_or_ids, frozen: bool = True) -> None:
        """Freeze (or, with frozen=False, release) particles: frozen ones are held in place
        with zero velocity, still exert contact forces and are skipped by the integrator.
        Contacts between two frozen particles are not evaluated (their history restarts
        from zero if they are released)."""
        rows = self._rows(mask_or_ids)
        st = self.state
        st.frozen[rows] = bool(frozen)
        if frozen:
            st.velocity[rows] = 0.0
            st.angular_velocity[rows] = 0.0
            st.acceleration[rows] = 0.0
            st.angular_acceleration[rows] = 0.0
        self._dirty = True

    def overlaps(self, position, radius) -> np.ndarray:
        """Boolean (M): which of the proposed spheres (position (M,3) m, radius m) overlap a
        live particle. Read-only."""
        pos = np.asarray(position, dtype=np.float64).reshape(-1, 3)
        rad = np.broadcast_to(np.asarray(radius, dtype=np.float64), (pos.shape[0],)).copy()
        st = self.state
        if st.n == 0 or pos.shape[0] == 0:
            return np.zeros(pos.shape[0], dtype=np.bool_)
        cell = float(st.radius.max() + rad.max())
        lo, dims, inv = self._grid(st.position, cell)
        grid = K.CellGrid(
            lo, float(inv), dims, np.empty(st.n, dtype=np.int64),
            np.empty(int(np.prod(dims)) + 1, dtype=np.int64), np.empty(st.n, dtype=np.int64),
        )  # fmt: skip
        K.bin_particles(st.n, st._position, grid)
        cnt = K.overlap_count(st.n, st._position, st._radius, grid, pos, rad)
        return cnt > 0

    # ------------------------------------------------------------------------------------
    # neighbour list
    def _alloc_pairs(self, cap: int) -> None:
        cap = int(cap)
        self._pair_cap = cap
        self._pair_a = np.zeros(cap, dtype=np.int64)
        self._pair_b = np.zeros(cap, dtype=np.int64)
        self._pair_key = np.zeros(cap, dtype=np.int64)
        self._hist = np.zeros((cap, 4))
        self._slot_a = np.zeros(cap, dtype=np.int64)
        self._slot_b = np.zeros(cap, dtype=np.int64)
        self._sbuf = np.zeros((2 * cap, 6))
        self._pflag = np.zeros(cap, dtype=np.uint8)

    def _wall_box(self):
        """(lo, hi) of the box that axis-aligned planar walls close on every axis (a wall
        with normal +e_k bounds axis k from below, -e_k from above), or None."""
        lo = np.full(3, -np.inf)
        hi = np.full(3, np.inf)
        for w in self.walls:
            k = int(np.argmax(np.abs(w.normal)))
            if abs(abs(float(w.normal[k])) - 1.0) > 1e-12 or np.any(w.velocity != 0):
                continue
            if w.normal[k] > 0:
                lo[k] = max(lo[k], float(w.point[k])) if np.isfinite(lo[k]) else \
                    float(w.point[k])
            else:
                hi[k] = min(hi[k], float(w.point[k]))
        return (lo, hi) if np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) else None

    def _grid(self, pos, cell):
        """Cell grid over the particles, bounded by the walls' box (one cell beyond it):
        a particle that left the box (or holds a non-finite position) is binned into an
        edge cell instead of stretching the grid."""
        return self._grid_from_bounds(pos.min(axis=0), pos.max(axis=0), pos.shape[0], cell)

    def _grid_from_bounds(self, pmin, pmax, n, cell):
        """:meth:`_grid` for n particles whose centres span [pmin, pmax] (m, 3 each)."""
        lo = np.asarray(pmin, dtype=np.float64) - 1e-9
        hi = np.asarray(pmax, dtype=np.float64) + 1e-9
        box = self._wall_box()
        if box is not None:
            lo = np.fmin(np.fmax(lo, box[0] - cell), box[1])
            hi = np.fmax(np.fmin(hi, box[1] + cell), lo + cell)
        ext = hi - lo
        limit = max(8 * n, 4096)
        while True:
            dims = np.maximum(np.ceil(ext / cell).astype(np.int64), 1)
            if int(np.prod(dims)) <= limit:
                break
            cell *= 1.25
        return lo, dims, 1.0 / cell

    def _skin(self) -> float:
        if self.skin is None:
            rmax = float(self.state.radius.max()) if self.state.n else 1e-3
            self.skin = 0.4 * rmax
        return self.skin

    def _bin(self, cell) -> None:
        st = self.state
        n = st.n
        self._lo, self._dims, self._inv_cell = self._grid(st.position, cell)
        ncell = int(np.prod(self._dims))
        if self._cell_start.shape[0] < ncell + 1:
            self._cell_start = np.empty(ncell + 1, dtype=np.int64)
        if self._cell_of.shape[0] < n:
            self._cell_of = np.empty(st.capacity, dtype=np.int64)
            self._cell_items = np.empty(st.capacity, dtype=np.int64)
        K.bin_particles(n, st._position, self._cell_grid())

    def _cell_grid(self):
        """The cell grid of the last :meth:`_bin` as a kernel argument group."""
        return K.CellGrid(self._lo, float(self._inv_cell), self._dims, self._cell_of,
                          self._cell_start, self._cell_items)  # fmt: skip

    def rebuild(self) -> None:
        """Rebuild the cell and Verlet lists now (history carried over by particle ids)."""
        with self._threads_for(self.state.n):
            self._rebuild()

    @contextlib.contextmanager
    def _threads_for(self, n: int):
        """One thread for fewer than :attr:`parallel_threshold` particles (the same bits
        either way), the configured number otherwise."""
        threads = numba.get_num_threads()
        small = n < self.parallel_threshold and threads > 1
        if small:
            numba.set_num_threads(1)
        try:
            yield
        finally:
            if small:
                numba.set_num_threads(threads)

    def _rebuild(self) -> None:
        st = self.state
        n = st.n
        if self.npairs:
            # the contact forces of the last step, which the new list no longer holds,
            # and the history of touching pairs by key
            self._saved_forces = (self.step, *self._listed_forces())
            keys, hs = K.touching_history(self.npairs, self._pair_key, self._hist)
        elif self._pending_history is not None:
            keys, hs = self._pending_history
        else:
            keys, hs = np.zeros(0, dtype=np.int64), np.zeros((0, 4))
        self._pending_history = None
        self._sync_capacity()
        skin = self._skin()
        if n == 0:
            self.npairs = 0
            self._first_start = np.zeros(1, dtype=np.int64)
            self._seg_start = np.zeros(1, dtype=np.int64)
            self._dirty = False
            self.n_builds += 1
            return
        cell = 2.0 * float(st.radius.max()) + skin
        self._bin(cell)
        if self.n_builds % self.sort_every == 0:
            perm = self._cell_items[:n].copy()
            st._permute(perm)
            self._whist[:n] = self._whist[:n][perm]
            self._wmask[:n] = self._wmask[:n][perm]
            self._bin(cell)
        counts = np.empty(n, dtype=np.int64)
        parts = self._particles()
        grid = self._cell_grid()
        kmax = self._kmax
        if kmax:  # one search into per-particle scratch rows (sized from the last build)
            if self._scratch.shape[0] < n * kmax:
                self._scratch = np.empty(int(1.2 * n) * kmax, dtype=np.int64)
            K.search_pairs(parts, grid, skin, kmax, self._scratch, counts)
        else:
            K.count_pairs(parts, grid, skin, counts)
        first_start = np.zeros(n + 1, dtype=np.int64)
        np.cumsum(counts, out=first_start[1:])
        npairs = int(first_start[-1])
        if npairs > self._pair_cap:  # overflow: re-allocate with headroom
            self._alloc_pairs(int(1.3 * npairs) + 64)
        most = int(counts.max())
        if kmax and most <= kmax:
            K.fill_pairs_from(parts, kmax, self._scratch, first_start, self._pair_a,
                              self._pair_b, self._pair_key)  # fmt: skip
        else:  # first build, or a particle with more partners than its row: search again
            K.fill_pairs(parts, grid, skin, first_start, self._pair_a, self._pair_b,
                         self._pair_key)  # fmt: skip
        self._kmax = most + max(4, most // 4)
        self.npairs = npairs
        self._first_start = first_start
        if self._rev_pairs.shape[0] < self._pair_cap:
            self._rev_pairs = np.empty(self._pair_cap, dtype=np.int64)
        self._seg_start = np.empty(n + 1, dtype=np.int64)
        K.contact_slots(
            n, npairs, self._pair_a, self._pair_b, st._ids, first_start, self._seg_start,
            self._rev_pairs, self._slot_a, self._slot_b,
        )  # fmt: skip
        self._sbuf[: 2 * npairs] = 0.0
        self._pflag[:npairs] = 0
        row_lo, row_hi = K.history_rows(keys, st._ids[:n])
        K.carry_history(npairs, self._pair_a, self._pair_key, self._hist, keys, hs, row_lo,
                        row_hi)  # fmt: skip
        self._pos0[:n] = st._position[:n]
        self._dirty = False
        self.n_builds += 1

    #: Below this many particles the kernels run on one thread (waking other threads
    #: costs more than it saves); results are the same bit for bit.
    parallel_threshold = 2000

    # ------------------------------------------------------------------------------------
    # time stepping
    def _wall_arrays(self):
        nw = len(self.walls)
        wp = np.zeros((max(nw, 1), 3))
        wn = np.zeros((max(nw, 1), 3))
        wv = np.zeros((max(nw, 1), 3))
        wlo = np.zeros((max(nw, 1), 3))
        whi = np.zeros((max(nw, 1), 3))
        wmu = np.zeros(max(nw, 1))
        for i, w in enumerate(self.walls):
            wp[i] = w.point
            wn[i] = w.normal
            wv[i] = w.velocity
            wlo[i] = w.lo
            whi[i] = w.hi
            wmu[i] = self.material.friction_wall if w.friction is None else w.friction
        return nw, wp, wn, wv, wlo, whi, wmu

    def _particles(self):
        """The live particles as a kernel argument group (views of the state's arrays)."""
        st = self.state
        return K.Particles(
            int(st.n), st._position, st._velocity, st._angular_velocity, st._acceleration,
            st._angular_acceleration, st._radius, st._mass, st._inertia, st._ids, st._frozen,
        )  # fmt: skip

    def _pair_list(self):
        """The Verlet list, its contact buffers and displacement tracking as a kernel
        argument group."""
        return K.PairList(
            int(self.npairs), self._pair_a, self._pair_b, self._slot_a, self._slot_b,
            self._hist, self._sbuf, self._pflag, self._seg_start, self._pos0, self._disp2,
            self._rec,
        )  # fmt: skip

    def _contact_params(self):
        """The material's contact law as a kernel argument group (per unit mass)."""
        mat = self.material
        t_c = mat.collision_time
        return K.ContactParams(
            float(Material.stiffness_per_mass(t_c, mat.restitution)),
            float(Material.damping_per_mass(t_c, mat.restitution)),
            float(Material.stiffness_per_mass(t_c, mat.e_wall)),
            float(Material.damping_per_mass(t_c, mat.e_wall)),
            float(mat.stiffness_ratio), float(mat.tangential_damping), float(mat.friction),
        )  # fmt: skip

    def _advance(self, n_steps: int) -> int:
        st = self.state
        dt = self.dt
        cp = self._contact_params()
        gx, gy, gz = (float(v) for v in self.gravity)
        nw, wp, wn, wv, wlo, whi, wmu = self._wall_arrays()
        done = 0
        resume = False
        while done < n_steps and not self._stop:
            if self._dirty:
                self.rebuild()
            block = n_steps - done
            for op in self.operations:
                nxt = op.trigger.next(self.step)
                if nxt is not None:
                    block = min(block, max(nxt - self.step, 1))
            moving = np.array([np.any(w.velocity != 0) for w in self.walls] or [False],
                              dtype=np.uint8)  # fmt: skip
            half = 0.5 * self._skin()
            n = st.n
            walls = K.WallSet(int(nw), self._whist, self._wmask, wp, wn, wv, wlo, whi, wmu,
                              moving)  # fmt: skip
            with self._threads_for(n):
                k, need = K.advance_block(
                    int(block), bool(resume), float(half * half), dt, gx, gy, gz,
                    self._particles(), self._pair_list(), walls, cp,
                )  # fmt: skip
            for i, w in enumerate(self.walls):
                if moving[i]:
                    w.point = wp[i].copy()
            resume = bool(need)
            if need:
                self.rebuild()
            done += k
            self.step += k
            self.time = self._t0 + (self.step - self._s0) * dt
            if k and self.operations:
                changed = False
                for op in self.operations:
                    if op.trigger(self.step):
                        op.act(self)
                        changed = True
                if changed:
                    # operations may have changed walls, gravity or the material
                    gx, gy, gz = (float(v) for v in self.gravity)
                    nw, wp, wn, wv, wlo, whi, wmu = self._wall_arrays()
        return done

    def run(self, n_steps: int) -> int:
        """Advance ``n_steps`` steps (fewer if an operation calls :meth:`stop`). Returns the
        number of steps taken; ``steps_per_second`` is updated."""
        n_steps = int(n_steps)
        if n_steps < 0:
            raise ConfigError(f"run: n_steps must be >= 0, got {n_steps}")
        self._stop = False
        t0 = _time.perf_counter()
        done = self._advance(n_steps)
        el = _time.perf_counter() - t0
        self.steps_per_second = done / el if el > 0 else float("inf")
        return done

    def run_for(self, duration: float) -> int:
        """Advance by ``duration`` seconds (rounded to whole steps)."""
        return self.run(int(round(duration / self.dt)))

    # ------------------------------------------------------------------------------------
    # diagnostics (read only)
    def contacts(self):
        """Touching particle pairs: (ids_a, ids_b, overlap (m), tangential history (m))."""
        a, b, delta, hist = self._touching_pairs()
        ids = self.state._ids
        return ids[a], ids[b], delta, hist

    def _touching_pairs(self):
        """Listed pairs that overlap now: array indices a, b, overlap (m) and a copy of
        their tangential history (m)."""
        st = self.state
        k = np.arange(self.npairs)
        a = self._pair_a[k]
        b = self._pair_b[k]
        d = st._position[a] - st._position[b]
        r = np.sqrt(dot3(d, d))
        delta = st._radius[a] + st._radius[b] - r
        t = delta > 0
        return a[t], b[t], delta[t], self._hist[k[t], :3].copy()

    def _listed_forces(self):
        """(keys, forces (P,3) on the lower id) of the listed pairs that touched at the
        last force evaluation, in list order (not sorted)."""
        k = np.flatnonzero(self._pflag[: self.npairs])
        return self._pair_key[k], self._sbuf[self._slot_a[k], :3]

    def contact_forces(self):
        """The particle-particle contact forces of the last step: (ids_a, ids_b, force
        (P,3) N on a from b), ids_a < ids_b, sorted by (ids_a, ids_b); the force the
        integrator used (boundary corrections included). Pairs that separated within the
        step carry their last (separation) force. Empty before the first step."""
        if self._saved_forces is not None and self._saved_forces[0] == self.step:
            _, keys, force = self._saved_forces
        elif self.npairs:
            # by ids: still right after particles were removed or frozen since the step
            keys, force = self._listed_forces()
        else:
            keys, force = np.zeros(0, dtype=np.int64), np.zeros((0, 3))
        order = np.argsort(keys)
        keys = keys[order]
        return keys >> 32, keys & 0xFFFFFFFF, force[order]

    def memory_bytes(self) -> int:
        """Bytes held in the engine's arrays (state, neighbour list, contact buffers and
        histories, including spare capacity)."""
        seen = set()
        total = 0
        for obj in (self, self.state):
            for v in vars(obj).values():
                if isinstance(v, np.ndarray) and id(v) not in seen:
                    seen.add(id(v))
                    total += v.nbytes
        return total

    def energy(self) -> dict:
        """Energies (J): kinetic (translation + rotation), elastic (normal and tangential
        springs of particle-particle and particle-wall contacts), gravitational
        (-m g.x, frozen particles included) and their sum."""
        st = self.state
        mat = self.material
        kin = st.kinetic_energy()
        kfac = Material.stiffness_per_mass(mat.collision_time, mat.restitution)
        kfac_w = Material.stiffness_per_mass(mat.collision_time, mat.e_wall)
        el = 0.0
        if self.npairs:
            a, b, delta, ht = self._touching_pairs()
            ma, mb = st._mass[a], st._mass[b]
            kn = ma * mb / (ma + mb) * kfac
            h2 = dot3(ht, ht)
            el += float(np.sum(0.5 * kn * delta**2 + 0.5 * mat.stiffness_ratio * kn * h2))
        for i, w in enumerate(self.walls):
            d = w.distance(st.position)
            delta = st.radius - d
            t = (delta > 0) & (d > -st.radius)
            kn = st.mass[t] * kfac_w
            h = self._whist[: st.n, i, :3][t]
            h2 = dot3(h, h)
            el += float(np.sum(0.5 * kn * delta[t] ** 2 + 0.5 * mat.stiffness_ratio * kn * h2))
        grav = float(-np.sum(st.mass * dot3(st.position, self.gravity)))
        return {"kinetic": kin, "elastic": el, "gravitational": grav,
                "total": kin + el + grav}  # fmt: skip

    # ------------------------------------------------------------------------------------
    # checkpoints
    def checkpoint_arrays(self) -> dict[str, np.ndarray]:
        """The whole dynamic state as named numpy arrays (for HDF5): particles, walls,
        material, time, step, and the contact history of touching pairs and wall contacts.
        :meth:`from_checkpoint_arrays` continues bitwise identically. Operations are not
        included (the scene adds them again)."""
        st = self.state
        d: dict[str, np.ndarray] = {"checkpoint_version": np.array(CHECKPOINT_VERSION)}
        for key in _PARTICLE_KEYS:
            d[key] = getattr(st, key).copy()
        d["next_id"] = np.array(st.next_id, dtype=np.int64)
        d["time"] = np.array(self.time)
        d["step"] = np.array(self.step, dtype=np.int64)
        d["time_origin"] = np.array(self._t0)
        d["step_origin"] = np.array(self._s0, dtype=np.int64)
        d["dt"] = np.array(self.dt)
        d["gravity"] = self.gravity.copy()
        d["skin"] = np.array(self._skin() if st.n else (self.skin or np.nan))
        d["sort_every"] = np.array(self.sort_every, dtype=np.int64)
        for key, val in self.material.to_dict().items():
            d["material." + key] = np.array(np.nan if val is None else float(val))
        nw = len(self.walls)
        d["wall_point"] = np.array([w.point for w in self.walls]).reshape(nw, 3)
        d["wall_normal"] = np.array([w.normal for w in self.walls]).reshape(nw, 3)
        d["wall_velocity"] = np.array([w.velocity for w in self.walls]).reshape(nw, 3)
        d["wall_lo"] = np.array([w.lo for w in self.walls]).reshape(nw, 3)
        d["wall_hi"] = np.array([w.hi for w in self.walls]).reshape(nw, 3)
        d["wall_friction"] = np.array(
            [np.nan if w.friction is None else w.friction for w in self.walls]
        ).reshape(nw)
        d["wall_name"] = np.array([w.name.encode() for w in self.walls], dtype="S64").reshape(nw)
        d["wall_history"] = self._whist[: st.n].copy()
        if self.npairs:
            keys, hs = K.active_history(self.npairs, self._pair_key, self._hist)
        elif self._pending_history is not None:
            keys, hs = self._pending_history
        else:
            keys, hs = np.zeros(0, dtype=np.int64), np.zeros((0, 4))
        d["contact_ids"] = np.stack([keys >> 32, keys & 0xFFFFFFFF], axis=1).astype(np.int64)
        d["contact_history"] = hs.copy()
        return d

    @classmethod
    def from_checkpoint_arrays(cls, d, operations=()) -> Simulation:
        """Rebuild a simulation from :meth:`checkpoint_arrays` output (a dict or an h5py
        group of arrays)."""
        try:
            arr = {k: np.asarray(d[k]) for k in d.keys()}
            ver = int(arr["checkpoint_version"])
            if ver != CHECKPOINT_VERSION:
                raise ConfigError(f"checkpoint: unsupported version {ver}")
            mat_kw = {}
            for key in Material.__dataclass_fields__:
                v = float(arr["material." + key])
                mat_kw[key] = None if (key == "restitution_wall" and math.isnan(v)) else v
            material = Material(**mat_kw)
            st = State(capacity=len(arr["ids"]))
            st.append(
                arr["position"].reshape(-1, 3),
                arr["radius"],
                mass=arr["mass"],
                velocity=arr["velocity"],
                angular_velocity=arr["angular_velocity"],
                frozen=arr["frozen"].astype(bool),
                ids=arr["ids"],
            )
            st.inertia[:] = arr["inertia"]
            st.acceleration[:] = arr["acceleration"].reshape(-1, 3)
            st.angular_acceleration[:] = arr["angular_acceleration"].reshape(-1, 3)
            st.next_id = int(arr["next_id"])
            walls = []
            for i in range(arr["wall_point"].shape[0]):
                fr = float(arr["wall_friction"][i])
                walls.append(
                    PlaneWall(
                        arr["wall_point"][i],
                        arr["wall_normal"][i],
                        velocity=arr["wall_velocity"][i],
                        lo=arr["wall_lo"][i],
                        hi=arr["wall_hi"][i],
                        friction=None if math.isnan(fr) else fr,
                        name=bytes(arr["wall_name"][i]).decode(),
                    )
                )
            skin = float(arr["skin"])
            sim = cls(
                st,
                material,
                walls,
                dt=float(arr["dt"]),
                gravity=arr["gravity"],
                skin=None if math.isnan(skin) else skin,
                sort_every=int(arr["sort_every"]),
                operations=operations,
            )
            # the exact normals (re-normalising could change the last bit)
            for i, w in enumerate(sim.walls):
                w.normal = arr["wall_normal"][i].astype(np.float64).copy()
            sim._whist[: st.n] = arr["wall_history"].reshape(st.n, len(walls), 4)
            touching = sim._whist[: st.n, :, 3] > 0
            bits = np.int64(1) << np.arange(len(walls), dtype=np.int64)
            sim._wmask[: st.n] = (touching * bits[None, :]).sum(axis=1)
            sim.step = int(arr["step"])
            sim.time = float(arr["time"])
            sim._t0 = float(arr["time_origin"])
            sim._s0 = int(arr["step_origin"])
            ci = arr["contact_ids"].reshape(-1, 2).astype(np.int64)
            keys = (ci[:, 0] << 32) | ci[:, 1]
            order = np.argsort(keys)
            sim._pending_history = (keys[order], arr["contact_history"].reshape(-1, 4)[order])
        except KeyError as exc:
            raise ConfigError(f"checkpoint: missing array {exc.args[0]!r}") from None
        return sim

    def __repr__(self) -> str:
        return (
            f"Simulation(n={self.state.n}, walls={len(self.walls)}, dt={self.dt:g}, "
            f"step={self.step}, time={self.time:g})"
        )
