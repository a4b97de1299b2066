"""The feed for the LAMMPS backend: an insertion schedule computed before the run.

LAMMPS's own inserters do not fit the paper's feed: ``fix pour`` inserts in bursts into a
static region at a rate set by a volume fraction, ``fix deposit`` inserts one particle of
one size every M steps. Here every particle's insertion is decided in advance, from the
shared feed schedule q(t) (:mod:`heapflow.feed`), and replayed into LAMMPS as
``create_atoms ... single`` batches (from Python, or from the standalone deck's
``in.feed``), so the run needs no Python at all.

The schedule
------------
* Diameters are drawn uniformly in [d_min, d_max]; particle k (volume v_k) is inserted at
  the time t_k at which the target solid volume T phi_bar int_{t_0}^{t} q dt reaches
  S_{k-1} + v_k / 2 (S: the volume inserted before). So at every moment the inserted
  volume is within half a particle of the target (the feed's exact ``volume``
  integral, no quadrature).
* Positions: x uniform in the feed zone [0, L_f] and y across the gap, both kept r + a
  small clearance from the walls, z on the insertion plane z_ins(t_k) = h_left(t_k) +
  drop_height, where h_left is the *predicted* surface height at the left wall: the heap
  area A(t) (initial heap plus int q dt) with a surface at the angle alpha:
  h_left = max(sqrt(2 A tan alpha), A/W + W tan alpha / 2) (a wedge against the left wall
  before the heap reaches the endwall, a uniformly rising heap after), so the plane rises
  with v_r = q/W once the heap spans the box.
* Inserted particles move straight down at ``insertion_speed`` v0. In free flight an earlier
  particle is always below a later one and falls faster, so a particle that does not
  overlap the stream when it is placed never overlaps it later: the schedule is checked
  for overlap once, here (random sequential placement, a bounded number of tries), and a
  rate that cannot be placed is refused before the run.
* Batches: LAMMPS inserts the particles of batch b (t_k in (t_{b-1}, t_b]) at t_b, each at
  the position and velocity it would have reached in free fall since t_k
  (z = z_ins - v0 tau - g tau^2/2, v_z = -(v0 + g tau), tau = t_b - t_k). The stream
  therefore delivers exactly the scheduled particles at the scheduled times; what lags is
  only the bookkeeping count of particles present, by at most one batch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from ..errors import ConfigError
from ..fixedmath import cube, tan_degrees
from ..units import STANDARD_GRAVITY as GRAVITY


@dataclass(frozen=True)
class SurfacePrediction:
    """Predicted surface height at the left wall from the heap area A (m^2 per unit gap).

    ``area0``: heap area at the start of the feed (m^2, 0 for an empty box); ``width`` W
    (m); ``angle`` alpha (deg)."""

    area0: float
    width: float
    angle: float

    def h_left(self, fed_area) -> np.ndarray:
        """Surface height at x = 0 (m) after ``fed_area`` (m^2) more has been fed."""
        a = self.area0 + np.asarray(fed_area, dtype=float)
        tan = tan_degrees(self.angle)
        wedge = np.sqrt(2.0 * np.maximum(a, 0.0) * tan)
        spanning = a / self.width + 0.5 * self.width * tan
        return np.maximum(wedge, spanning)


@dataclass
class InsertionSchedule:
    """Every inserted particle: scheduled time ``t`` (s), position at that time ``x, y, z``
    (m), diameter ``d`` (m); plus the insertion speed ``v0`` (m/s, downward) and the feed
    parameters used. Sorted by time."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    d: np.ndarray
    v0: float
    gap: float
    phi_bar: float
    t0: float

    @property
    def n(self) -> int:
        return int(self.t.size)

    @property
    def volume(self) -> np.ndarray:
        """Volume of each particle (m^3)."""
        return math.pi / 6.0 * cube(self.d)

    def inserted_volume(self, t) -> np.ndarray:
        """Solid volume scheduled up to time(s) ``t`` (m^3)."""
        cum = np.concatenate([[0.0], np.cumsum(self.volume)])
        return cum[np.searchsorted(self.t, np.asarray(t, dtype=float), side="right")]

    def state_at(self, idx: np.ndarray, t_b: float):
        """Positions (k, 3) and velocities (k, 3) of particles ``idx`` at time ``t_b`` >= their
        scheduled times, in free fall from their insertion point."""
        tau = t_b - self.t[idx]
        if np.any(tau < -1e-12):
            raise ValueError("state_at: a batch time before a scheduled insertion")
        tau = np.maximum(tau, 0.0)
        z = self.z[idx] - self.v0 * tau - 0.5 * GRAVITY * tau * tau
        pos = np.column_stack([self.x[idx], self.y[idx], z])
        vel = np.zeros((idx.size, 3))
        vel[:, 2] = -(self.v0 + GRAVITY * tau)
        return pos, vel


def invert_volume(schedule, t0: float, t1: float, levels: np.ndarray, scale: float):
    """Times t in [t0, t1] at which scale * schedule.volume(t0, t) first reaches each level
    (bisection on the exact integral; levels beyond the end give t > t1)."""
    levels = np.asarray(levels, dtype=float)
    q0 = schedule.antiderivative(t0)
    lo = np.full(levels.shape, t0)
    hi = np.full(levels.shape, t1)
    total = scale * (schedule.antiderivative(t1) - q0)
    beyond = levels > total
    for _ in range(64):
        mid = 0.5 * (lo + hi)
        v = scale * (schedule.antiderivative(mid) - q0)
        below = v < levels
        lo = np.where(below, mid, lo)
        hi = np.where(below, hi, mid)
    out = hi
    out[beyond] = np.inf
    return out


@numba.njit(cache=True)
def _place_stream(t, zins, r, x_lo, x_hi, y_lo, y_hi, v0, g, max_tries, seed,
                  out_x, out_y):  # fmt: skip
    """Random sequential placement of the falling stream: particle k at height zins[k] at
    time t[k], x in [x_lo[k], x_hi[k]], y in [y_lo[k], y_hi[k]], not overlapping any earlier
    particle at its free-fall position at t[k]. Returns the index of the first particle that
    could not be placed in ``max_tries`` tries, or -1."""
    np.random.seed(seed)
    n = t.shape[0]
    rmax = 0.0
    for k in range(n):
        if r[k] > rmax:
            rmax = r[k]
    for k in range(n):
        placed = False
        for _ in range(max_tries):
            xk = x_lo[k] + (x_hi[k] - x_lo[k]) * np.random.random()
            yk = y_lo[k] + (y_hi[k] - y_lo[k]) * np.random.random()
            ok = True
            j = k - 1
            while j >= 0:
                tau = t[k] - t[j]
                zj = zins[j] - v0 * tau - 0.5 * g * tau * tau
                dz = zins[k] - zj
                if dz >= r[k] + rmax:
                    break  # every earlier particle is lower still
                dx = xk - out_x[j]
                dy = yk - out_y[j]
                rs = r[k] + r[j]
                if dx * dx + dy * dy + dz * dz < rs * rs:
                    ok = False
                    break
                j -= 1
            if ok:
                out_x[k] = xk
                out_y[k] = yk
                placed = True
                break
        if not placed:
            return k
    return -1


def make_schedule(
    schedule, t0: float, t1: float, *, gap: float, phi_bar: float, feed_zone_width: float,
    d_min: float, d_max: float, surface: SurfacePrediction, drop_height: float,
    insertion_speed: float, seed: int, clearance: float = 1e-5, max_tries: int = 500,
    rate_label: str = "feed",
) -> InsertionSchedule:  # fmt: skip
    """The insertion schedule for feeding ``schedule`` (q(t), m^2/s) from ``t0`` to ``t1``
    (s) into a gap ``gap`` (m) at phi_bar, in the feed zone [0, feed_zone_width] (m)."""
    rng = np.random.default_rng(seed)
    scale = gap * phi_bar  # bulk area per gap -> solid volume
    v_total = scale * schedule.volume(t0, t1)
    v_mean = math.pi / 6.0 * cube(0.5 * (d_min + d_max))
    n_est = int(v_total / v_mean * 1.2) + 16
    d = rng.uniform(d_min, d_max, n_est) if d_max > d_min else np.full(n_est, d_min)
    vol = math.pi / 6.0 * cube(d)
    cum_before = np.concatenate([[0.0], np.cumsum(vol)[:-1]])
    levels = cum_before + 0.5 * vol
    t = invert_volume(schedule, t0, t1, levels, scale)
    keep = np.isfinite(t) & (t <= t1)
    t, d = t[keep], d[keep]
    r = 0.5 * d
    fed_area = np.asarray(schedule.antiderivative(t)) - schedule.antiderivative(t0)
    zins = surface.h_left(fed_area) + drop_height
    x_lo = r + clearance
    x_hi = feed_zone_width - r - clearance
    y_lo = r + clearance
    y_hi = gap - r - clearance
    if np.any(x_hi <= x_lo) or np.any(y_hi <= y_lo):
        raise ConfigError(
            "geometry.feed_zone_width: the feed zone or the gap is narrower than a particle"
        )
    xs = np.zeros(t.size)
    ys = np.zeros(t.size)
    bad = _place_stream(
        t, zins, r, x_lo, x_hi, y_lo, y_hi, float(insertion_speed), GRAVITY, max_tries,
        int(seed) % (2**32), xs, ys,
    )
    if bad >= 0:
        q = float(schedule.rate(t[bad]))
        raise ConfigError(
            f"{rate_label}: the rate {q * 1e4:.3g} cm^2/s at t = {t[bad]:.4g} s cannot be "
            f"inserted without overlap (no free place for a particle in {max_tries} tries; "
            "widen geometry.feed_zone_width or raise feeder.insertion_speed)"
        )
    return InsertionSchedule(
        t=t, x=xs, y=ys, z=zins, d=d, v0=float(insertion_speed), gap=gap,
        phi_bar=phi_bar, t0=t0,
    )
