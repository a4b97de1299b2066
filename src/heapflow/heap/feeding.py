"""The heap's feed strategies: how particles enter the box and when the stages change.

The scene (:mod:`heapflow.heap.scene`) calls one of these at its feed points; both follow
the same stage sequence (``relax`` or ``fill``, ``q1``, ``main``) and the same feed
record (target and inserted volume, count):

:class:`LiveFeed` (our engines)
    the :class:`~heapflow.heap.feeder.FeedInserter`: every ``feeder.interval_steps`` it
    places particles without overlap in a slab ``drop_height`` above the surface at the
    left wall, keeping the inserted volume within half a particle of T phi_bar int q dt.
    The fill stage ends when the measured surface reaches the endwall; the fill-then-
    schedule switch keeps the target continuous (``FeedInserter.switch``). With
    ``feeder.ballistic`` the particles fall in the scene's collision-free stream
    (:mod:`.ballistic`) and enter the engine just before they could touch anything.
:class:`ReplayFeed` (LAMMPS, and its standalone deck)
    a schedule computed in advance (:mod:`heapflow.backends.lammps_feed`): every
    particle's time, place and free-fall state, and the stage steps, so that the deck
    and the driver feed the same particles and no rank has to gather the heap to insert.
    The fill-then-schedule switch is a :class:`FillThenSchedule` feed schedule.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from ..dem.triggers import AtSteps, Periodic
from ..errors import HeapflowError
from ..feed import FeedSchedule
from ..fixedmath import tan_degrees
from ..units import STANDARD_GRAVITY
from .feeder import FeedInserter
from .prepare import lattice_fraction, packed_heap
from .steps import step_counts


class FillThenSchedule(FeedSchedule):
    """``fill_rate`` (m^2/s) before ``t_switch`` (s), then ``schedule`` (exact
    integrals)."""

    def __init__(self, fill_rate: float, t_switch: float, schedule: FeedSchedule):
        self.fill_rate = float(fill_rate)
        self.t_switch = float(t_switch)
        self.schedule = schedule

    def rate(self, t):
        t_arr = np.asarray(t, dtype=float)
        out = np.where(t_arr < self.t_switch, self.fill_rate, self.schedule.rate(t_arr))
        return out if np.ndim(t) else float(out)

    def antiderivative(self, t):
        t_arr = np.asarray(t, dtype=float)
        q_s = self.schedule.antiderivative(self.t_switch)
        out = np.where(
            t_arr < self.t_switch,
            q_s + self.fill_rate * (t_arr - self.t_switch),
            self.schedule.antiderivative(np.maximum(t_arr, self.t_switch)),
        )
        return out if np.ndim(t) else float(out)

    @property
    def initial_rate(self) -> float:
        return self.fill_rate

    @property
    def final_rate(self) -> float:
        return self.schedule.final_rate

    def max_rate(self) -> float:
        return max(self.fill_rate, self.schedule.max_rate())


def packed_initial_heap(cfg, rng, profile=None) -> tuple[np.ndarray, np.ndarray]:
    """The built heap of ``preparation.method = "packed"`` (positions (N, 3) m, radii m),
    sorted by (z, x, y) so that ids grow upwards; with ``preparation.compaction =
    "random"`` the lattice is filled higher by the compaction a full collapse would
    give. ``profile``: the (x, h) of ``preparation.surface`` if the caller has read it
    already (None: read it here)."""
    p, pr = cfg.particles, cfg.preparation
    g = cfg.geometry
    c = 1.0
    if pr.compaction == "random":
        c = lattice_fraction(g.gap, p.diameter, p.polydispersity)
        c = min(1.0, c / cfg.feeder.phi_bar)
    pos, rad = packed_heap(g.width, g.gap, p.diameter, p.polydispersity, pr.angle,
                           pr.base_height, rng, compaction=c,
                           profile=cfg.surface_profile() if profile is None else profile)
    order = np.lexsort((pos[:, 1], pos[:, 0], pos[:, 2]))
    return pos[order], rad[order]


class Feed(Protocol):
    """What the scene asks of a feed strategy (:class:`LiveFeed`, :class:`ReplayFeed`).
    Steps are the engine's step numbers; times in s (``t`` study time, t = 0 at the
    change; ``feed_time`` the time the feed schedule is read at)."""

    kind: str
    """``"live"`` or ``"replay"`` (recorded in the run)."""
    fixed_steps: dict | None
    """The stage steps fixed in advance (``s_q1``, ``s_zero``, ``s_sample0``, ``s_end``),
    or None when the run finds them as it goes."""
    note: str | None
    """A line for the run's log after a resume, or None."""

    def initial(self) -> tuple[np.ndarray, np.ndarray, str, str]:
        """(positions (N, 3), radii (N), first stage, log line) of a new run."""

    def stage_end(self, stage: str) -> int | None:
        """The step at which ``stage`` ends (relax) or may end at the latest (fill)."""

    def fill_timeout(self) -> HeapflowError | None:
        """The error of a fill that ran out of time (None: the fill cannot time out)."""

    def fill_done(self, surface: np.ndarray) -> bool:
        """Whether the fill is over, from the measured surface (m per surface bin)."""

    def begin_q1(self, engine_time: float, t: float) -> None:
        """Follow the feed schedule from study time ``t`` on."""

    def trigger(self):
        """The insertion trigger now (:mod:`heapflow.dem.triggers`; None: none due)."""

    def insert(self, engine, step: int, feed_time: float) -> None:
        """Put the particles due at ``feed_time`` into ``engine`` (or in flight)."""

    def observe_surface(self, surface: np.ndarray, x_surface: np.ndarray) -> None:
        """The surface just sampled (the live feed inserts above it)."""

    def record(self, t: float, step: int) -> tuple[float, float, float, int]:
        """(t, target volume, inserted volume (m^3), inserted count): the feed record."""

    def totals(self, t: float, step: int) -> dict:
        """The run's feed totals for run.h5's attributes."""

    def stream_summary(self, step: int) -> dict | None:
        """The in-flight stream's counters, or None without one."""

    def state(self) -> dict:
        """The feed's checkpoint state (JSON-ready)."""

    def state_arrays(self) -> dict:
        """The feed's checkpoint arrays (the particles in flight)."""

    def load_state(self, meta: dict, step: int, arrays: dict | None = None) -> None:
        """Continue from :meth:`state` and :meth:`state_arrays` at ``step``."""


class LiveFeed:
    """Adaptive insertion by :class:`FeedInserter` (see the module docstring).

    ``cfg`` a resolved heap config, ``rng`` the run's generator (the inserter draws its
    first diameter before the packed heap is built), ``height`` the box height (m)."""

    kind = "live"
    fixed_steps = None  # the stage steps are found as the run goes

    def __init__(self, cfg, rng, height: float):
        fd, p = cfg.feeder, cfg.particles
        self.cfg = cfg
        self.sched = cfg.schedule()
        self.rng = rng
        self.n_insert = int(fd.interval_steps)
        steps = step_counts(cfg)
        self.n_relax, self.n_fill_max = steps.relax, steps.fill_max
        self.inserter = FeedInserter(
            cfg.geometry.feed_zone_width, cfg.geometry.gap, fd.phi_bar, p.diameter,
            p.polydispersity, fd.drop_height, fd.slab_thickness, fd.insertion_speed, rng,
            z_max=height - p.d_max)
        self.ballistic = bool(fd.ballistic)
        #: the particles in flight (:mod:`.ballistic`); None with ``feeder.ballistic`` off
        #: (until a checkpoint written with it on brings some)
        self.stream = self._new_stream(height) if self.ballistic else None
        self._height = float(height)
        self.n_initial = None  # particles the engine started with (known once built)
        self.note = None  # a line for the run's log after a resume
        # a speed no engine particle near the stream exceeds (twice the free fall from the
        # top of the box at the insertion speed): pads the region the stream checks
        self._speed_bound = 2.0 * math.sqrt(fd.insertion_speed * fd.insertion_speed
                                            + 2.0 * STANDARD_GRAVITY * height)

    def _new_stream(self, height: float):
        from ..engines.base import box_walls
        from .ballistic import BallisticStream

        cfg = self.cfg
        g = cfg.geometry
        return BallisticStream(cfg.dt, (0.0, 0.0, -STANDARD_GRAVITY),
                               box_walls(g.width, g.gap, height), cfg.handoff_distance)

    # --- preparation ----------------------------------------------------------------------
    def initial(self):
        """(positions, radii, first stage, log line) of a new run."""
        cfg, p = self.cfg, self.cfg.preparation
        if p.method == "packed":
            profile = cfg.surface_profile()  # read once: the profile may be a run file
            pos, rad = packed_initial_heap(cfg, self.rng, profile)
            w = cfg.geometry.width
            shape = f"alpha = {p.angle} deg"
            top = p.base_height + w * tan_degrees(p.angle)
            if profile is not None:
                top = p.base_height + float(np.max(profile[1]) - np.interp(w, *profile))
                shape = f"the steady surface of {p.surface}"
            self.inserter.set_surface(top)
            self.n_initial = len(rad)  # the engine's first ids: 0 ... n - 1
            return pos, rad, "relax", (
                f"built a packed heap of {len(rad)} particles ({shape}, h at the endwall "
                f"{p.base_height} m)")
        self.inserter.set_surface(0.0)
        self.n_initial = 0
        rate = p.fill_rate if p.fill_rate is not None else self.sched.initial_rate
        self.inserter.switch(0.0, rate)
        return np.zeros((0, 3)), np.zeros(0), "fill", (
            f"filling an empty box at {rate * 1e4:.4g} cm^2/s")

    def stage_end(self, stage: str) -> int | None:
        """The step at which ``relax`` ends, or the latest step ``fill`` may end."""
        return {"relax": self.n_relax, "fill": self.n_fill_max}.get(stage)

    def fill_timeout(self) -> HeapflowError:
        return HeapflowError(
            f"preparation: the heap did not reach the endwall within fill_max_time = "
            f"{self.cfg.preparation.fill_max_time} s")

    def fill_done(self, surface: np.ndarray) -> bool:
        """The fill stage ends when the surface at the endwall reaches the base height."""
        end = surface[-2:] if surface.size > 1 else surface
        return bool(np.isfinite(end).all() and end.min() >= self.cfg.preparation.base_height)

    def begin_q1(self, engine_time: float, t: float) -> None:
        """Follow the schedule from study time ``t``; the target stays continuous across
        the switch (the fill ran on the engine's time axis)."""
        fd = self.inserter
        fd.v_base = fd.target_volume(engine_time) if fd.schedule is not None \
            else fd.inserted_volume
        fd.t_ref, fd.schedule = t, self.sched

    # --- feeding ------------------------------------------------------------------------
    def trigger(self):
        """Every ``feeder.interval_steps`` while the feed is on or particles are in
        flight."""
        if self.inserter.schedule is None and not self.in_flight:
            return None
        return Periodic(self.n_insert)

    @property
    def in_flight(self) -> int:
        """Particles in flight (0 with the ballistic stream off)."""
        return 0 if self.stream is None else self.stream.n

    def insert(self, engine, step: int, feed_time: float) -> None:
        """Insert the particles due at ``feed_time`` (s) without overlap: into the engine,
        or with ``feeder.ballistic`` into the stream, which hands to the engine those that
        could touch something before the next feed event (:mod:`.ballistic`)."""
        if self.stream is not None and not self.ballistic:
            # feeder.ballistic turned off on a resume: the checkpoint's stream goes first
            self.stream.advance_to(step)
            self._hand_over(engine, True)
            self.stream = None
        if self.stream is not None:
            self._insert_ballistic(engine, step, feed_time)
            return
        live = engine.gather(("position", "radius"), region=self.insertion_region())
        pos, vel, rad = self.inserter.insert(feed_time, live["position"], live["radius"])
        if rad.size:
            engine.add_particles(pos, rad, velocity=vel)

    def _insert_ballistic(self, engine, step: int, feed_time: float) -> None:
        st = self.stream
        st.advance_to(step)
        # the next feed event (an engine with an event stride may stop up to a stride
        # later), before which no particle left in flight may touch anything
        nxt = Periodic(self.n_insert).next(step) + max(int(engine.event_stride), 1) - 1
        tau = (nxt - step) * self.cfg.dt
        # how far a collision within tau could turn an engine particle off its line:
        # twice the largest closing speed, over the whole interval
        deflection = 4.0 * self._speed_bound * tau
        boxes = [b for b in (self.insertion_region(),
                             st.region(tau, self._speed_bound * tau)) if b is not None]
        if not boxes:  # no insertion plane yet and nothing in flight
            return
        lo, hi = (np.asarray(b, dtype=float) for b in boxes[0])
        if len(boxes) > 1:
            lo, hi = np.minimum(lo, boxes[1][0]), np.maximum(hi, boxes[1][1])
        # gathered a shell wider, so that the particles that could touch those near the
        # stream are seen too (the shell's own are taken as deflectable)
        shell = (2.0 * self.inserter.d_mean * (1 + self.inserter.poly) + 2.0 * deflection
                 + 2.0 * self._speed_bound * tau + STANDARD_GRAVITY * tau * tau)
        live = engine.gather(("position", "velocity", "radius"),
                             region=(lo - shell, hi + shell))
        # the inserter's overlap test sees the stream's particles as the engine's
        first = self.n_initial + self.inserter.inserted_count
        pos, vel, rad = self.inserter.insert(
            feed_time, np.concatenate([live["position"], st.position]),
            np.concatenate([live["radius"], st.radius]))
        st.release(first + np.arange(rad.size), pos, vel, rad)
        self._hand_over(engine, st.due(tau, live, deflection, (lo, hi)))

    def _hand_over(self, engine, mask) -> None:
        """The in-flight particles of ``mask`` (all: True) go to the engine, with the
        ids they got at insertion."""
        st = self.stream
        if mask is True:
            mask = np.ones(st.n, dtype=bool)
        if not mask.any():
            return
        ids, pos, vel, rad = st.pop(mask)
        engine.add_particles(pos, rad, velocity=vel, ids=ids)

    def insertion_region(self):
        """The box (lo, hi; m) holding every particle the inserter checks for overlaps
        (within two radii of the insertion slab), or None before the slab is placed."""
        fd = self.inserter
        if not math.isfinite(fd.z_feed):
            return None
        pad = 2.0 * 0.5 * fd.d_mean * (1 + fd.poly) * (1 + 1e-9)
        return ((-np.inf, -np.inf, fd.z_feed - pad),
                (fd.lf + pad, np.inf, fd.z_feed + fd.slab + pad))

    def observe_surface(self, surface: np.ndarray, x_surface: np.ndarray) -> None:
        """Keep the insertion plane above the measured surface in the feed zone."""
        left = surface[(x_surface < self.cfg.geometry.feed_zone_width) & np.isfinite(surface)]
        if left.size:
            self.inserter.set_surface(float(left.max()))
        if self.stream is not None:
            self.stream.observe_surface(x_surface, surface)

    def record(self, t: float, step: int) -> tuple[float, float, float, int]:
        """(t, target volume, inserted volume, inserted count) of the feed record."""
        fd = self.inserter
        return (t, fd.target_volume(t), fd.inserted_volume, fd.inserted_count)

    def totals(self, t: float, step: int) -> dict:
        fd = self.inserter
        return {"inserted_volume": fd.inserted_volume, "inserted_count": fd.inserted_count,
                "failed_insertions": fd.failed_attempts, "target_volume": fd.target_volume(t)}

    def stream_summary(self, step: int) -> dict | None:
        """The ballistic stream's counters (:meth:`BallisticStream.summary`) over the
        steps since the first insertion, or None with it off."""
        if self.stream is None:
            return None
        return self.stream.summary(step)

    # --- checkpoint ---------------------------------------------------------------------
    def state(self) -> dict:
        out = {"feeder": self.inserter.state(), "rng": self.rng.bit_generator.state,
               "n_initial": self.n_initial}
        if self.stream is not None:
            out["ballistic"] = self.stream.state()
        return out

    def state_arrays(self) -> dict:
        """The in-flight particles (the checkpoint's /heap/stream_* arrays)."""
        if self.stream is None:
            return {}
        return {f"stream_{k}": v for k, v in self.stream.arrays().items()}

    def load_state(self, meta: dict, step: int, arrays: dict | None = None) -> None:
        self.rng.bit_generator.state = meta["rng"]
        self.inserter.load_state(meta["feeder"], self.sched)
        if meta.get("ballistic") is not None:
            if self.stream is None:  # written with the stream on: empty it at once
                self.stream = self._new_stream(self._height)
            self.stream.load(meta["ballistic"], {k[7:]: v for k, v in (arrays or {}).items()
                                                 if k.startswith("stream_")})
        elif self.stream is not None:  # a checkpoint without a stream: nothing in flight
            n0 = meta.get("n_initial")
            if n0 is None:  # written before the stream existed: the ids are not known
                self.stream, self.ballistic = None, False
                self.note = ("resume: the checkpoint predates the ballistic feed stream; "
                             "the run continues with feeder.ballistic off")
            else:
                self.stream.step = int(step)
        self.n_initial = meta.get("n_initial")


class ReplayFeed:
    """Insertion replayed from a schedule computed in advance (see the module docstring).

    ``plan`` holds the schedule and the stage steps: ``insertion``
    (:class:`~heapflow.backends.lammps_feed.InsertionSchedule`), ``insert_step`` (the
    step each particle enters), ``initial_position``/``initial_radius``, ``s_q1``,
    ``s_zero``, ``s_sample0``, ``s_end``, ``time(step)``, ``target_volume(t)`` and
    ``inserted_upto(step)`` (as :class:`heapflow.backends.lammps.LammpsScene`)."""

    kind = "replay"
    note = None  # nothing to say after a resume

    def __init__(self, cfg, plan):
        self.cfg = cfg
        self.plan = plan
        self.fixed_steps = {"s_q1": plan.s_q1, "s_zero": plan.s_zero,
                            "s_sample0": plan.s_sample0, "s_end": plan.s_end}
        self.done = 0  # particles of the schedule inserted so far
        self._trigger = AtSteps(plan.insert_step)

    def initial(self):
        p = self.cfg.preparation
        stage = "relax" if p.method == "packed" else "fill"
        pos, rad = self.plan.initial_position, self.plan.initial_radius
        return pos, rad, stage, (
            f"{len(rad)} initial particles, {self.plan.insertion.n} to feed from a schedule "
            f"({p.method} preparation)")

    def stage_end(self, stage: str) -> int | None:
        return self.plan.s_q1 if stage in ("relax", "fill") else None

    def fill_timeout(self):  # the plan ends the fill at s_q1
        return None

    def fill_done(self, surface) -> bool:
        return False

    def begin_q1(self, engine_time: float, t: float) -> None:
        pass

    def trigger(self):
        """The steps at which scheduled particles enter."""
        return self._trigger

    def insert(self, engine, step: int, feed_time: float) -> None:
        """Insert the particles due at or before ``step`` and not yet inserted, in their
        free-fall state at ``step``."""
        lo = self.done
        hi = self.plan.inserted_upto(step)
        if hi <= lo:
            return
        idx = np.arange(lo, hi)
        pos, vel = self.plan.insertion.state_at(idx, self.plan.time(step))
        engine.add_particles(pos, 0.5 * self.plan.insertion.d[idx], velocity=vel)
        self.done = hi

    def observe_surface(self, surface, x_surface) -> None:
        pass

    def _inserted(self, step: int) -> tuple[int, float]:
        n_in = self.plan.inserted_upto(step)
        return n_in, float(np.sum(self.plan.insertion.volume[:n_in]))

    def record(self, t: float, step: int) -> tuple[float, float, float, int]:
        n_in, vol = self._inserted(step)
        return (t, self.plan.target_volume(t), vol, n_in)

    def totals(self, t: float, step: int) -> dict:
        n_in, vol = self._inserted(step)
        return {"inserted_volume": vol, "inserted_count": n_in, "failed_insertions": 0,
                "target_volume": self.plan.target_volume(t)}

    stream = None  # no ballistic stream: the schedule inserts in free-fall states
    in_flight = 0

    def stream_summary(self, step: int) -> None:
        return None

    def state(self) -> dict:
        return {}

    def state_arrays(self) -> dict:
        return {}

    def load_state(self, meta: dict, step: int, arrays: dict | None = None) -> None:
        self.done = self.plan.inserted_upto(step)
