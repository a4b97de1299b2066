"""The feed inserter: particles enter the feed zone so that the inserted solid volume follows
T phi_bar times the integral of q(t).

The target solid volume (m^3) since the feed was switched on at ``t_ref`` is

    V_target(t) = V_base + T phi_bar * Q(t_ref, t),

with Q the exact integral of the feed schedule (:meth:`heapflow.feed.FeedSchedule.volume`),
so no quadrature error accumulates over a run. At every insertion the inserter adds
particles (diameters drawn in advance) while ``V_inserted + v_next / 2 <= V_target``: right
after an insertion |V_target - V_inserted| <= v_max / 2, and with insertions every
``interval`` steps such that the target grows by at most v_min / 2 in between, the deficit
never exceeds one particle volume.

Positions are uniform at random in the insertion slab: x in [r, L_f - r] (the feed zone
next to the left wall), y in [r, T - r] (the whole gap), z in [z_f + r, z_f + s - r], with
z_f kept ``drop_height`` above the measured surface at the left end (it only moves up), and
rejected if they overlap a particle already there or one placed in the same insertion.
A particle that cannot be placed (``max_attempts`` tries) waits for the next insertion;
the shortfall is counted and reported as the achieved rate.
"""

from __future__ import annotations

import math

import numpy as np

from ..fixedmath import cube


class FeedInserter:
    """Inserts particles in the feed zone. Lengths in m, times in s, volumes in m^3.

    Parameters: ``feed_zone_width`` L_f, ``gap`` T, ``phi_bar``, ``d_mean`` and
    ``polydispersity`` (d uniform in d (1 +- p)), ``drop_height``, ``slab_thickness`` s,
    ``speed`` (downward speed of inserted particles, m/s), ``rng`` a numpy Generator (its
    state is part of the checkpoint).
    """

    def __init__(self, feed_zone_width, gap, phi_bar, d_mean, polydispersity, drop_height,
                 slab_thickness, speed, rng, max_attempts=60, z_max=np.inf):
        self.lf = float(feed_zone_width)
        self.gap = float(gap)
        self.phi_bar = float(phi_bar)
        self.d_mean = float(d_mean)
        self.poly = float(polydispersity)
        self.drop_height = float(drop_height)
        self.slab = float(slab_thickness)
        self.speed = float(speed)
        self.rng = rng
        self.max_attempts = int(max_attempts)
        self.z_max = float(z_max)
        # accumulators (checkpointed)
        self.schedule = None  # a FeedSchedule, or a constant rate (float), or None (off)
        self.t_ref = 0.0
        self.v_base = 0.0
        self.inserted_volume = 0.0
        self.inserted_count = 0
        self.failed_attempts = 0
        self.z_feed = -np.inf
        self.next_radius = self._draw_radius()

    # --- the target -----------------------------------------------------------------
    def _draw_radius(self) -> float:
        lo, hi = 1.0 - self.poly, 1.0 + self.poly
        return 0.5 * self.d_mean * float(self.rng.uniform(lo, hi))

    def bulk_integral(self, t) -> float:
        """Integral of q from t_ref to t (m^2 per unit gap)."""
        if self.schedule is None:
            return 0.0
        if isinstance(self.schedule, float):
            return self.schedule * (t - self.t_ref)
        return float(self.schedule.volume(self.t_ref, t))

    def target_volume(self, t: float) -> float:
        """V_target(t) = V_base + T phi_bar Q(t_ref, t) (m^3)."""
        return self.v_base + self.gap * self.phi_bar * self.bulk_integral(t)

    def switch(self, t: float, schedule) -> None:
        """From time ``t`` follow ``schedule`` (a FeedSchedule, a constant rate in m^2/s, or
        None for feed off); the target is continuous across the switch."""
        self.v_base = self.target_volume(t) if self.schedule is not None else self.inserted_volume
        self.t_ref = float(t)
        self.schedule = float(schedule) if isinstance(schedule, int | float) else schedule

    def set_surface(self, h_left: float) -> None:
        """Keep the insertion plane ``drop_height`` above the surface at the left end h_left
        (m); it never moves down."""
        if math.isfinite(h_left):
            z = min(h_left + self.drop_height, self.z_max - self.slab)
            self.z_feed = max(self.z_feed, z)

    @staticmethod
    def interval_steps(dt, gap, phi_bar, q_max, d_min, cap=400) -> int:
        """Steps between insertions so that the target grows by at most half the smallest
        particle volume in between."""
        rate = gap * phi_bar * q_max
        if rate <= 0:
            return cap
        v_min = math.pi / 6 * cube(d_min)
        return int(max(1, min(cap, math.floor(0.5 * v_min / (rate * dt)))))

    # --- insertion ------------------------------------------------------------------
    def insert(self, t: float, position: np.ndarray, radius: np.ndarray):
        """Particles to add at time ``t``, given the live particles (position (N,3), radius
        (N)). Returns (position (k,3), velocity (k,3), radius (k))."""
        target = self.target_volume(t)
        out_p: list[np.ndarray] = []
        out_r: list[float] = []
        if self.schedule is None or not math.isfinite(self.z_feed):
            return self._pack(out_p, out_r)
        z0, z1 = self.z_feed, self.z_feed + self.slab
        rmax = 0.5 * self.d_mean * (1 + self.poly)
        near = (position[:, 0] < self.lf + 2 * rmax) & (position[:, 2] > z0 - 2 * rmax) & (
            position[:, 2] < z1 + 2 * rmax
        )
        others_p = position[near]
        others_r = radius[near]
        while self.inserted_volume + 0.5 * self._vol(self.next_radius) <= target:
            r = self.next_radius
            p = self._place(r, z0, z1, others_p, others_r, out_p, out_r)
            if p is None:
                break
            out_p.append(p)
            out_r.append(r)
            self.inserted_volume += self._vol(r)
            self.inserted_count += 1
            self.next_radius = self._draw_radius()
        return self._pack(out_p, out_r)

    @staticmethod
    def _vol(r: float) -> float:
        return 4.0 / 3.0 * math.pi * cube(r)

    def _place(self, r, z0, z1, others_p, others_r, new_p, new_r):
        lo = np.array([r, r, z0 + r])
        hi = np.array([self.lf - r, self.gap - r, max(z1 - r, z0 + r)])
        cand = lo + (hi - lo) * self.rng.random((self.max_attempts, 3))
        ok = np.ones(self.max_attempts, dtype=bool)
        if others_p.shape[0]:
            d2 = ((cand[:, None, :] - others_p[None, :, :]) ** 2).sum(-1)
            ok &= (d2 >= (r + others_r[None, :]) ** 2).all(axis=1)
        if new_p:
            npos = np.asarray(new_p)
            nrad = np.asarray(new_r)
            d2 = ((cand[:, None, :] - npos[None, :, :]) ** 2).sum(-1)
            ok &= (d2 >= (r + nrad[None, :]) ** 2).all(axis=1)
        idx = np.flatnonzero(ok)
        if idx.size == 0:
            self.failed_attempts += 1
            return None
        return cand[idx[0]]

    def _pack(self, out_p, out_r):
        k = len(out_p)
        pos = np.asarray(out_p, dtype=float).reshape(k, 3)
        vel = np.zeros((k, 3))
        vel[:, 2] = -self.speed
        return pos, vel, np.asarray(out_r, dtype=float)

    # --- checkpoint -----------------------------------------------------------------
    def state(self) -> dict:
        """Accumulators as JSON-able scalars (the schedule itself comes from the config)."""
        kind = "off" if self.schedule is None else (
            "constant" if isinstance(self.schedule, float) else "schedule")
        return {
            "kind": kind,
            "rate": self.schedule if isinstance(self.schedule, float) else 0.0,
            "t_ref": self.t_ref, "v_base": self.v_base,
            "inserted_volume": self.inserted_volume, "inserted_count": self.inserted_count,
            "failed_attempts": self.failed_attempts, "z_feed": self.z_feed,
            "next_radius": self.next_radius,
        }

    def load_state(self, d: dict, schedule) -> None:
        kind = d["kind"]
        self.schedule = None if kind == "off" else (
            float(d["rate"]) if kind == "constant" else schedule)
        self.t_ref = float(d["t_ref"])
        self.v_base = float(d["v_base"])
        self.inserted_volume = float(d["inserted_volume"])
        self.inserted_count = int(d["inserted_count"])
        self.failed_attempts = int(d["failed_attempts"])
        self.z_feed = float(d["z_feed"])
        self.next_radius = float(d["next_radius"])
