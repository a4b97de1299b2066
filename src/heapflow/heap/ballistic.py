"""The collision-free feed stream: particles in flight between the insertion slab and the
heap, kept by the scene instead of the engine (``feeder.ballistic``).

A particle released without overlap in the insertion slab falls under gravity alone: it
cannot touch another particle or a wall until it comes near the heap, so the engine's
pair search, wall checks and neighbour lists do nothing useful for it. The scene keeps it
*in flight* and hands it to the engine (:meth:`Engine.add_particles`, with its position,
velocity and id at that step) at the last feed event before it could touch anything. At
every feed event, over the time tau to the next one (the horizon):

* ``surface``: its lowest point comes within ``feeder.handoff_distance`` (default 3 d) of
  the heap's measured surface below it (the highest surface bin under it, from the last
  sample), by the closed form z(t) = z0 + v0 t - g t^2 / 2;
* ``particle``: it could come within ``deflection`` of an engine particle near the stream
  (the heap's top grains, a bouncing grain, a particle handed over earlier): the gap
  between the two, each moving in a straight line (the fall of the in-flight one
  relative to a supported grain added as g tau^2 / 2), at its smallest over the horizon.
  ``deflection`` is how far a collision within the horizon could turn the engine particle
  off its line (4 v_max tau, with v_max twice the free fall from the top of the box);
* ``wall``: it approaches a wall and comes within the handoff distance of touching it
  (the exact closed form of its distance); walls it moves parallel to (the side walls of
  a vertical stream) never call it;
* ``pair``: it could touch another in-flight particle: both move under the same g, so
  their relative motion is exactly a straight line, and both go.

Ids. Each particle gets at insertion the id the engine would have given it then (the
engine's count of particles so far) and takes it into the engine, so ids, and with them
the engine's sums in canonical (id) order, are those of a run without the stream.

Exactness. The in-flight state is advanced by the engine's own arithmetic for a particle
without contacts (velocity Verlet with the constant acceleration g: v += g dt/2,
x += v dt, v += g dt/2, operation for operation as :mod:`heapflow.dem.kernels` does it), so
a particle handed over has the bits it would have had in the engine, and a heap run gives
the same bits with the stream on or off on our CPU engine (tested: the scene pin). Velocity
Verlet is exact for a constant acceleration, so this state is the closed form at the step
times up to round-off (tested to 1e-12 m). The GPU engine's compiler may fuse
multiply-adds, so there the two agree to round-off, not bit for bit.

In-flight particles are real particles of the stream: every gather of the scene that
feeds the fields, the surface, the health checks, the insertion's overlap test and the
snapshots includes them, with their ids, in id order (:meth:`BallisticStream.merge`); the
static-bed skipping sees only the engine's particles (an in-flight particle is never at
rest in the bed).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ..engines.base import in_region

#: Why particles went to the engine (counters in the log and run.h5's attributes).
REASONS = ("surface", "wall", "pair", "particle")


@numba.njit(cache=True)
def free_flight(pos, vel, n_steps, dt, g):
    """Advance ``pos``/``vel`` (M, 3; m, m/s, in place) by ``n_steps`` steps of velocity
    Verlet with the constant acceleration ``g`` (3, m/s^2) and no contact: the operations
    of the engine's kick-drift and gather-kick for a particle without forces, in the same
    order, so the same bits."""
    h = 0.5 * dt
    m = pos.shape[0]
    hg0 = h * g[0]
    hg1 = h * g[1]
    hg2 = h * g[2]
    for _ in range(n_steps):
        for i in range(m):
            v = vel[i, 0] + hg0
            pos[i, 0] = pos[i, 0] + dt * v
            vel[i, 0] = v + hg0
            v = vel[i, 1] + hg1
            pos[i, 1] = pos[i, 1] + dt * v
            vel[i, 1] = v + hg1
            v = vel[i, 2] + hg2
            pos[i, 2] = pos[i, 2] + dt * v
            vel[i, 2] = v + hg2


def closed_form(x0, v0, t, g):
    """Position (m) and velocity (m/s) at time ``t`` (s) after release from ``x0`` with
    ``v0`` under the constant acceleration ``g``: x0 + v0 t + g t^2 / 2, v0 + g t."""
    x0, v0, g = (np.asarray(a, dtype=float) for a in (x0, v0, g))
    return x0 + v0 * t + 0.5 * g * t * t, v0 + g * t


@numba.njit(cache=True)
def _min_gap(dx, dy, dz, vx, vy, vz, tau):
    """min over t in [0, tau] of |d + v t| (straight-line relative motion)."""
    vv = vx * vx + vy * vy + vz * vz
    t = 0.0
    if vv > 0.0:
        t = -(dx * vx + dy * vy + dz * vz) / vv
        t = min(max(t, 0.0), tau)
    ex = dx + vx * t
    ey = dy + vy * t
    ez = dz + vz * t
    return math.sqrt(ex * ex + ey * ey + ez * ez)


@numba.njit(cache=True)
def _first_above(zs, x):
    """The first index of the sorted ``zs`` whose value exceeds ``x``."""
    lo = 0
    hi = zs.shape[0]
    while lo < hi:
        mid = (lo + hi) >> 1
        if zs[mid] <= x:
            lo = mid + 1
        else:
            hi = mid
    return lo


@numba.njit(cache=True)
def _speed(v):
    return math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


@numba.njit(cache=True)
def meeting_pairs(pos, vel, rad, order, zs, tau, tol, due):
    """Set ``due`` for both particles of every pair that could touch within ``tau``
    (s), each on a straight line: min over [0, tau] of |d + v t| - r_i - r_j <= ``tol``
    (m); ``order`` sorts the particles by z, ``zs`` their z in that order. For two
    in-flight particles (both under the same g) that is exact."""
    m = pos.shape[0]
    if m < 2:
        return
    rmax = 0.0
    vmax = 0.0
    for i in range(m):
        rmax = max(rmax, rad[i])
        vmax = max(vmax, _speed(vel[i]))
    reach = 2.0 * rmax + tol + 2.0 * vmax * tau
    for a in range(m):
        i = order[a]
        hi = _first_above(zs, zs[a] + reach)
        for b in range(a + 1, hi):
            j = order[b]
            gap = _min_gap(pos[i, 0] - pos[j, 0], pos[i, 1] - pos[j, 1],
                           pos[i, 2] - pos[j, 2], vel[i, 0] - vel[j, 0],
                           vel[i, 1] - vel[j, 1], vel[i, 2] - vel[j, 2], tau)
            if gap - rad[i] - rad[j] <= tol:
                due[i] = True
                due[j] = True


@numba.njit(cache=True)
def _wall_gap(x, v, r, wall, g, tau):
    """(gap now, smallest gap over [0, tau]) (m) between a sphere (centre x, velocity v,
    radius r, acceleration g) and a plane (``wall``: a point, then the normal into the
    box), by the closed form d(t) = d0 + (v.n) t + (g.n) t^2 / 2 - r."""
    wp = wall[:3]
    wn = wall[3:]
    d0 = ((x[0] - wp[0]) * wn[0] + (x[1] - wp[1]) * wn[1] + (x[2] - wp[2]) * wn[2]) - r
    a = v[0] * wn[0] + v[1] * wn[1] + v[2] * wn[2]
    b = 0.5 * (g[0] * wn[0] + g[1] * wn[1] + g[2] * wn[2])
    dmin = min(d0, d0 + a * tau + b * tau * tau)
    if b > 0.0:
        tv = -a / (2.0 * b)
        if 0.0 < tv < tau:
            dmin = min(dmin, d0 - a * a / (4.0 * b))
    return d0, dmin


@numba.njit(cache=True)
def near_walls(pos, vel, rad, walls, g, tau, margin, due):
    """Set ``due`` for particles that approach a wall (``walls`` (W, 6): a point of each
    plane, then its normal into the box) and come within ``margin`` (m) of touching it
    within ``tau`` (s), or touch it; walls a particle moves parallel to never count."""
    for i in range(pos.shape[0]):
        for w in range(walls.shape[0]):
            d0, dmin = _wall_gap(pos[i], vel[i], rad[i], walls[w], g, tau)
            if dmin <= 0.0 or (dmin < d0 and dmin <= margin):
                due[i] = True


@numba.njit(cache=True)
def near_surface(pos, vel, rad, g, tau, margin, x0, dx, h, due):
    """Set ``due`` for particles whose lowest point comes within ``margin`` (m) of the
    heap's surface within ``tau`` (s): the highest surface bin (``h`` on bins of width
    ``dx`` from ``x0``, NaN: none) within r + margin of the particle's x."""
    nb = h.shape[0]
    for i in range(pos.shape[0]):
        lo = max(int(math.floor((pos[i, 0] - rad[i] - margin - x0) / dx)), 0)
        hi = min(int(math.floor((pos[i, 0] + rad[i] + margin - x0) / dx)), nb - 1)
        top = -np.inf
        for b in range(lo, hi + 1):
            if h[b] > top:  # NaN compares False
                top = h[b]
        z1 = pos[i, 2] + vel[i, 2] * tau + 0.5 * g[2] * tau * tau
        if min(pos[i, 2], z1) - rad[i] - top <= margin:
            due[i] = True


@numba.njit(cache=True)
def _turn(x, v, r, ppos, pvel, prad, p, tau, tol, gabs):
    """(deflection, touched) of a sphere (x, v, r) from partner ``p`` of ppos/pvel/prad:
    twice their relative speed plus g tau, times tau, if they could touch within tau
    (straight-line gap <= tol)."""
    wx = v[0] - pvel[p, 0]
    wy = v[1] - pvel[p, 1]
    wz = v[2] - pvel[p, 2]
    gap = _min_gap(x[0] - ppos[p, 0], x[1] - ppos[p, 1], x[2] - ppos[p, 2], wx, wy, wz,
                   tau)
    if gap - r - prad[p] <= tol:
        return 2.0 * (math.sqrt(wx * wx + wy * wy + wz * wz) + gabs * tau) * tau, True
    return 0.0, False


@numba.njit(cache=True)
def _margin(x, v, r, edge, eng, gone, ng, skip_e, skip_g, reach, walls, g, tau,
            deflection):
    """The gap (m) an in-flight particle keeps from an engine particle (x, v, r; index
    ``skip_e`` of ``eng`` or ``skip_g`` of ``gone``, -1: neither): how far contacts
    within ``tau`` could turn it off its straight line, i.e. for every partner it could
    touch within ``tau`` (straight-line gap <= ``deflection`` + g tau^2; walls too) twice
    the relative speed plus g tau, times tau (the most a collision with restitution
    <= 1 can change its velocity, applied over the whole interval), at most
    ``deflection`` (the most for any particle: twice the largest speed a particle can
    have, times tau), and that where ``edge``: its neighbourhood was not gathered; plus
    g tau^2 / 2 where it may be supported, plus 1e-9 m. With no possible partner it flies
    exactly under g, as the in-flight particles do, and only touching it counts.
    ``eng`` = (position, velocity, radius, order by z, z in that order), ``gone`` =
    (position, velocity, radius) of which the first ``ng``."""
    gabs = max(abs(g[0]), abs(g[1]), abs(g[2]))
    slack = 0.5 * gabs * tau * tau
    tol = deflection + 2.0 * slack
    epos, evel, erad, order, zs = eng
    gpos, gvel, grad = gone
    defl = 0.0
    touched = edge
    for a in range(_first_above(zs, x[2] - reach - 1e-300), _first_above(zs, x[2] + reach)):
        p = order[a]
        if p != skip_e:
            d, t = _turn(x, v, r, epos, evel, erad, p, tau, tol, gabs)
            defl += d
            touched |= t
    for p in range(ng):
        if p != skip_g:
            d, t = _turn(x, v, r, gpos, gvel, grad, p, tau, tol, gabs)
            defl += d
            touched |= t
    for w in range(walls.shape[0]):
        d0, dmin = _wall_gap(x, v, r, walls[w], g, tau)
        if dmin <= tol:
            speed = abs(v[0] * walls[w, 3] + v[1] * walls[w, 4] + v[2] * walls[w, 5])
            defl += 2.0 * (speed + gabs * tau) * tau
            touched = True
    defl = deflection if edge else min(defl, deflection)
    return defl + (slack if touched else 0.0) + 1e-9


@numba.njit(cache=True)
def stream_box(pos, vel, rad, g, tau, pad):
    """(lo, hi) (m): the box of the centres over [0, tau] (closed form; the extreme of a
    parabola along an axis lies at an end of the interval or at its vertex, and the
    ends bound it here: tau is short against the fall), padded by ``pad`` + 2 r_max."""
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    rmax = 0.0
    for i in range(pos.shape[0]):
        rmax = max(rmax, rad[i])
        for c in range(3):
            a = pos[i, c]
            b = a + vel[i, c] * tau + 0.5 * g[c] * tau * tau
            lo[c] = min(lo[c], a, b)
            hi[c] = max(hi[c], a, b)
    p = pad + 2.0 * rmax
    return lo - p, hi + p


@numba.njit(cache=True)
def handoff_reasons(pos, vel, rad, isort, eng, inner, surf, walls, g, tau, margin,
                    deflection):
    """Why each in-flight particle (pos, vel, rad; ``isort`` = (order by z, z in that
    order)) goes to the engine now (0: it stays; 1 surface, 2 wall, 3 pair, 4 particle:
    see the module docstring), so that none that stays could touch anything within
    ``tau`` (s). ``eng``: the engine's particles around the stream (position, velocity,
    radius, order by z, z in that order), those outside the box ``inner`` (2, 3) with
    neighbourhoods not all gathered (:func:`_margin`); ``surf``: (x0, dx, h) of
    :func:`near_surface`. The particles going now join the engine's, until no more go."""
    m = pos.shape[0]
    epos, evel, erad, order, zs = eng
    k0 = epos.shape[0]
    why = np.zeros(m, dtype=np.int8)
    surface = np.zeros(m, dtype=np.bool_)
    near_surface(pos, vel, rad, g, tau, margin, surf[0], surf[1], surf[2], surface)
    wall = np.zeros(m, dtype=np.bool_)
    near_walls(pos, vel, rad, walls, g, tau, margin, wall)
    pair = np.zeros(m, dtype=np.bool_)
    meeting_pairs(pos, vel, rad, isort[0], isort[1], tau, 1e-9, pair)
    for i in range(m):
        why[i] = 1 if surface[i] else (2 if wall[i] else (3 if pair[i] else 0))
    edge = np.zeros(k0, dtype=np.bool_)
    for j in range(k0):
        for c in range(3):
            if not inner[0, c] <= epos[j, c] <= inner[1, c]:
                edge[j] = True
    gabs = max(abs(g[0]), abs(g[1]), abs(g[2]))
    vmax = 0.0
    rmax = 0.0
    for i in range(m):
        vmax = max(vmax, _speed(vel[i]))
        rmax = max(rmax, rad[i])
    for j in range(k0):
        vmax = max(vmax, _speed(evel[j]))
        rmax = max(rmax, erad[j])
    # the farthest two particles can matter to each other: contact, their closing over
    # tau, the largest margin
    mmax = deflection + 0.5 * gabs * tau * tau + 1e-9
    reach = 2.0 * rmax + mmax + 2.0 * vmax * tau
    gone = (np.empty((m, 3)), np.empty((m, 3)), np.empty(m))
    gpos, gvel, grad = gone
    # typed (not literal) constants: one compiled _margin for both call sites
    ng = np.int64(0)
    none = np.int64(-1)
    no_edge = np.bool_(False)
    went = np.zeros(m, dtype=np.bool_)
    while True:
        memo_e = np.full(k0, np.nan)
        memo_g = np.full(m, np.nan)
        for i in range(m):
            if why[i] != 0:
                continue
            x, v, r = pos[i], vel[i], rad[i]
            for a in range(_first_above(zs, x[2] - reach - 1e-300),
                           _first_above(zs, x[2] + reach)):
                k = order[a]
                gap = _min_gap(x[0] - epos[k, 0], x[1] - epos[k, 1], x[2] - epos[k, 2],
                               v[0] - evel[k, 0], v[1] - evel[k, 1], v[2] - evel[k, 2],
                               tau) - r - erad[k]
                if gap > mmax:
                    continue
                if np.isnan(memo_e[k]):
                    memo_e[k] = _margin(epos[k], evel[k], erad[k], edge[k], eng, gone, ng,
                                        k, none, reach, walls, g, tau, deflection)
                if gap <= memo_e[k]:
                    why[i] = 4
                    break
            if why[i] != 0:
                continue
            for k in range(ng):
                gap = _min_gap(x[0] - gpos[k, 0], x[1] - gpos[k, 1], x[2] - gpos[k, 2],
                               v[0] - gvel[k, 0], v[1] - gvel[k, 1], v[2] - gvel[k, 2],
                               tau) - r - grad[k]
                if gap > mmax:
                    continue
                if np.isnan(memo_g[k]):
                    memo_g[k] = _margin(gpos[k], gvel[k], grad[k], no_edge, eng, gone,
                                        ng, none, k, reach, walls, g, tau, deflection)
                if gap <= memo_g[k]:
                    why[i] = 4
                    break
        added = 0
        for i in range(m):
            if why[i] != 0 and not went[i]:
                went[i] = True
                for c in range(3):  # element by element: a row assignment would compile
                    gpos[ng, c] = pos[i, c]  # numba's shape-error formatting (~3 s cold)
                    gvel[ng, c] = vel[i, c]
                grad[ng] = rad[i]
                ng += 1
                added += 1
        if added == 0:
            return why


class BallisticStream:
    """The particles in flight (see the module docstring), in insertion order.

    ``dt`` (s), ``gravity`` (3, m/s^2), ``walls`` (planes with ``point`` and ``normal``),
    ``handoff_distance`` (m). The state (ids, positions, velocities, radii, the step they
    are at, the last surface seen, the counters) is part of the checkpoint
    (:meth:`state`, :meth:`arrays`)."""

    def __init__(self, dt: float, gravity, walls, handoff_distance: float):
        self.dt = float(dt)
        self.g = np.asarray(gravity, dtype=np.float64).reshape(3)
        self.walls = list(walls)
        self._walls = np.array([[*w.point, *w.normal] for w in self.walls],
                               dtype=float).reshape(-1, 6)
        self.margin = float(handoff_distance)
        self.ids = np.zeros(0, dtype=np.int64)
        self.position = np.zeros((0, 3))
        self.velocity = np.zeros((0, 3))
        self.radius = np.zeros(0)
        self.step = 0  # the step the state is at
        self.first_step = None  # the step of the first release
        self.observe_surface(np.zeros(0), np.zeros(0))  # (bin centres, h) of a sample
        self.handed = 0
        self.max_in_flight = 0
        self.particle_steps = 0  # in-flight particle-steps (the engine's work saved)
        self.reasons = dict.fromkeys(REASONS, 0)

    @property
    def n(self) -> int:
        return int(self.radius.size)

    def advance_to(self, step: int) -> None:
        """Bring the state to ``step`` (never backwards)."""
        k = int(step) - self.step
        if k < 0:
            raise ValueError(f"ballistic stream: at step {self.step}, asked for {step}")
        if k and self.n:
            free_flight(self.position, self.velocity, k, self.dt, self.g)
            self.particle_steps += k * self.n
        self.step = int(step)

    def release(self, ids, position, velocity, radius) -> None:
        """Particles inserted now (at :attr:`step`) join the stream with their ids."""
        if not len(radius):
            return
        if self.first_step is None:
            self.first_step = self.step
        self.ids = np.concatenate([self.ids, np.asarray(ids, dtype=np.int64)])
        self.position = np.concatenate([self.position, np.asarray(position, dtype=float)])
        self.velocity = np.concatenate([self.velocity, np.asarray(velocity, dtype=float)])
        self.radius = np.concatenate([self.radius, np.asarray(radius, dtype=float)])
        self.max_in_flight = max(self.max_in_flight, self.n)

    def observe_surface(self, x_bins, surface) -> None:
        """The heap's surface (m) on the bins ``x_bins`` (regular, from x = 0) at the last
        sample."""
        self.surface = (np.array(x_bins, dtype=float), np.array(surface, dtype=float))
        xb, h = self.surface
        if xb.size == 0:  # no sample yet
            xb, h = np.ones(1), np.full(1, np.nan)
        dx = float(xb[1] - xb[0]) if xb.size > 1 else 2.0 * float(xb[0])
        self._surf = (float(xb[0]) - 0.5 * dx, dx, np.ascontiguousarray(h))

    # --- decisions ----------------------------------------------------------------------
    def region(self, tau: float, pad: float):
        """The box (lo, hi; m) holding every engine particle that could matter to the
        stream within ``tau`` (s): the stream's extent over [0, tau], padded by ``pad``
        (m) plus the handoff distance; None when nothing is in flight."""
        if not self.n:
            return None
        return stream_box(self.position, self.velocity, self.radius, self.g, float(tau),
                          float(pad) + self.margin)

    def due(self, tau: float, others: dict, deflection: float, inner=None) -> np.ndarray:
        """Mask of the in-flight particles that go to the engine now, so that none left
        could touch anything within ``tau`` (s) (:func:`handoff_reasons`). ``others``:
        the engine's particles around the stream (``position``, ``velocity``,
        ``radius``); ``inner`` (lo, hi; m): the box inside which their neighbourhoods
        were gathered too (None: everywhere); ``deflection`` (m): the most a collision
        within ``tau`` could turn any engine particle off its line. Counts why in
        :attr:`reasons`."""
        if not self.n:
            return np.zeros(0, dtype=bool)
        k = others["radius"].size
        box = np.array([[-np.inf] * 3, [np.inf] * 3] if inner is None else inner,
                       dtype=float)
        epos = np.ascontiguousarray(others["position"], dtype=float).reshape(k, 3)
        eorder = np.argsort(epos[:, 2], kind="stable")
        iorder = np.argsort(self.position[:, 2], kind="stable")
        eng = (epos, np.ascontiguousarray(others["velocity"], dtype=float).reshape(k, 3),
               np.ascontiguousarray(others["radius"], dtype=float), eorder,
               np.ascontiguousarray(epos[eorder, 2]))
        why = handoff_reasons(
            self.position, self.velocity, self.radius,
            (iorder, np.ascontiguousarray(self.position[iorder, 2])), eng, box,
            self._surf, self._walls, self.g, float(tau), self.margin, float(deflection))
        counts = np.bincount(why, minlength=len(REASONS) + 1)
        for code, name in enumerate(REASONS, start=1):
            self.reasons[name] += int(counts[code])
        return why > 0

    def pop(self, mask: np.ndarray):
        """The particles of ``mask`` (ids, position, velocity, radius), removed from the
        stream."""
        out = (self.ids[mask], self.position[mask], self.velocity[mask], self.radius[mask])
        self._keep(~mask)
        self.handed += int(out[0].size)
        return out

    def _keep(self, keep: np.ndarray) -> None:
        self.ids, self.radius = self.ids[keep], self.radius[keep]
        self.position, self.velocity = self.position[keep], self.velocity[keep]

    def discard(self, ids) -> int:
        """Remove in-flight particles by id (a lost particle); returns how many."""
        drop = np.isin(self.ids, np.asarray(ids, dtype=np.int64))
        self._keep(~drop)
        return int(drop.sum())

    # --- the scene's gathers ------------------------------------------------------------
    def merge(self, data: dict, names, region=None) -> dict:
        """``data`` (an engine gather of ``names``, id order) with the in-flight
        particles (inside ``region``) added, in id order: as the engine would have
        returned them had it taken them at insertion."""
        if not self.n:
            return data
        rows = slice(None) if region is None else in_region(self.position, region)
        extra = {
            "ids": self.ids[rows], "position": self.position[rows],
            "velocity": self.velocity[rows], "radius": self.radius[rows],
        }
        k = extra["ids"].size
        if not k:
            return data
        extra["angular_velocity"] = np.zeros((k, 3))
        extra["frozen"] = np.zeros(k, dtype=bool)
        if "ids" in data:
            ids = np.concatenate([data["ids"], extra["ids"]])
        else:
            ids = None
        out = {}
        for name in names:
            a = data[name]
            out[name] = np.concatenate([a, extra[name].astype(a.dtype, copy=False)])
        if ids is not None and ids.size > k and ids[-k - 1] > ids[-k]:
            order = np.argsort(ids, kind="stable")  # some engine ids are higher
            out = {name: a[order] for name, a in out.items()}
        return out

    # --- checkpoint ---------------------------------------------------------------------
    def state(self) -> dict:
        return {"step": self.step, "first_step": self.first_step, "handed": self.handed,
                "max_in_flight": self.max_in_flight, "particle_steps": self.particle_steps,
                "reasons": dict(self.reasons)}

    def arrays(self) -> dict[str, np.ndarray]:
        return {"ids": self.ids, "position": self.position, "velocity": self.velocity,
                "radius": self.radius, "surface_x": self.surface[0],
                "surface_h": self.surface[1]}

    def load(self, state: dict, arrays: dict | None) -> None:
        self.step = int(state["step"])
        first = state.get("first_step")
        self.first_step = None if first is None else int(first)
        self.handed = int(state["handed"])
        self.max_in_flight = int(state["max_in_flight"])
        self.particle_steps = int(state["particle_steps"])
        self.reasons = {k: int(state["reasons"].get(k, 0)) for k in REASONS}
        a = arrays or {}

        def get(key, width=None, dtype=float):
            shape = (-1,) if width is None else (-1, width)
            return np.array(a.get(key, ()), dtype=dtype).reshape(shape)

        self.ids = get("ids", dtype=np.int64)
        self.position = get("position", 3)
        self.velocity = get("velocity", 3)
        self.radius = get("radius")
        self.observe_surface(get("surface_x"), get("surface_h"))

    def summary(self, step: int) -> dict:
        """Counters for the log and run.h5's attributes at ``step``; the mean count in
        flight is over the steps since the first release."""
        total_steps = 0 if self.first_step is None else step - self.first_step
        return {"ballistic_handed": self.handed, "ballistic_in_flight": self.n,
                "ballistic_max_in_flight": self.max_in_flight,
                "ballistic_particle_steps": self.particle_steps,
                "ballistic_mean_in_flight": self.particle_steps / max(total_steps, 1),
                **{f"ballistic_handoff_{k}": v for k, v in self.reasons.items()}}
