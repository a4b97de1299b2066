"""The bounded-heap scene, written once for every engine.

:class:`HeapScene` owns the experiment: the box, the feed (:mod:`.feeding`), the
preparation, the steady-state check, static-bed skipping (:mod:`.skipping`), the sampled
fields (:mod:`.sampling`), snapshots, the run store (:mod:`heapflow.io.store`),
checkpoints, resume, signals, progress and the end of the run. It drives any engine
through :class:`heapflow.engines.Engine` and never touches an engine's internals.

Stages (study time t: t = 0 is the start of the transition, preparation runs at t < 0):
``relax`` (method ``packed``: the built heap settles with the feed off), ``fill`` (method
``fill``: feed at ``preparation.fill_rate`` until the heap reaches the endwall), ``q1``
(feed from the schedule for ``preparation.duration``, t from -duration to 0; the steady
check runs over its last ``steady_window`` seconds), ``main`` (t from 0 to
``run.duration``).

Per-step order: the step plan, :data:`heapflow.heap.plan.STEP_PLAN` (stage changes,
insert, sample, skip, snapshot, steady check), the one written statement of it. The
engine runs uninterrupted up to the next step at which an operation's trigger may fire
(rounded up to the engine's ``event_stride``); there the scene walks the plan, then
updates the progress and writes a checkpoint when one is due (every
``run.checkpoint_interval`` of wall time, at t = 0, on a signal, at the end). Each
trigger (:mod:`heapflow.dem.triggers`: ``Periodic``, ``On``, ``AtSteps``) fires on step
numbers only, so a resumed run is bitwise identical to an uninterrupted one; the run's
durations become steps in one place, :func:`heapflow.heap.steps.step_counts`. Particles
are handled in id order wherever order matters.

The scene's gathers for sampling, health checks and snapshots include the particles in
flight (:meth:`HeapScene.gather`), so that the fields and snapshots are those of a run
with the stream off; static-bed skipping sees the engine's particles only, and the
checkpoint holds the stream beside the engine's state.
"""

from __future__ import annotations

import contextlib
import json
import math
import signal
import time as _time
from pathlib import Path

import numpy as np

from ..config import to_toml_dict
from ..dem.triggers import On, Or, Periodic
from ..engines.base import physics_differences
from ..errors import DataFileError, HeapflowError, SimulationError
from ..io.atomic import check_free_space
from ..io.checkpoint import read_latest_checkpoint, write_checkpoint
from ..io.rundir import RunDir
from ..io.runlog import append_log
from ..io.store import RunStoreWriter, append_buffered
from ..provenance import provenance, to_json, utc_now
from ..units import STANDARD_GRAVITY
from .health import OVERLAP_WARNING, overlap_warning
from .plan import plan_triggers, run_plan
from .sampling import FieldSampler
from .skipping import classify_with_config
from .steps import step_counts, steps_on_stride


class RunInterrupted(HeapflowError):
    """The run stopped on SIGINT/SIGTERM after writing a checkpoint."""


class HeapScene:
    """One bounded-heap run in ``rundir`` on an engine.

    ``cfg`` a resolved :class:`~heapflow.heap.config.HeapRunConfig`; ``engine_type`` the
    engine's class (it provides ``create(setup)`` and ``restore(setup, dir, arrays,
    meta)``, plus ``create``/``restore`` keyword arguments in ``engine_options``);
    ``feed`` a :class:`~heapflow.heap.feeding.Feed` (:class:`~heapflow.heap.feeding.LiveFeed`
    or :class:`~heapflow.heap.feeding.ReplayFeed`); ``progress`` a callable
    ``update(scene)`` or None. Use :func:`heapflow.heap.run_heap` or
    :func:`heapflow.backends.lammps.run_lammps`."""

    def __init__(self, cfg, rundir: Path, engine_type, feed, progress=None,
                 engine_options: dict | None = None, checkpoint_interval: float | None = None,
                 log_prefix: str = ""):  # fmt: skip
        from .. import dem
        from ..engines import EngineSetup, box_walls

        self.cfg = cfg
        self.rundir = Path(rundir)
        self.engine_type = engine_type
        self.engine_options = dict(engine_options or {})
        self.feed = feed
        self.progress = progress
        self.log_prefix = log_prefix
        self.sched = cfg.schedule()
        g, c, s = cfg.geometry, cfg.contact, cfg.sampling
        self.W, self.T, self.H = g.width, g.gap, cfg.box_height(self.sched)
        self.dt = cfg.dt
        material = dem.Material(
            collision_time=c.collision_time, restitution=c.restitution, friction=c.friction,
            friction_wall=c.wall_friction, stiffness_ratio=c.tangential_stiffness_ratio,
            density=cfg.particles.density)
        self.setup = EngineSetup(walls=box_walls(self.W, self.T, self.H),
                                 gravity=(0.0, 0.0, -STANDARD_GRAVITY), material=material,
                                 dt=self.dt, density=cfg.particles.density,
                                 threads=cfg.run.threads or None)
        steps = step_counts(cfg)
        self.n_sample, self.n_window, self.n_skip = steps.sample, steps.window, steps.skip
        self.n_snap, self.n_prep, self.n_main = steps.snapshot, steps.prep, steps.main
        self.sampler = FieldSampler(self.W, self.H, self.T, cfg.feeder.phi_bar, s.dx, s.dz,
                                    s.surface_bin, cfg.particles.diameter, s.surface_fraction)
        self.store = RunStoreWriter(RunDir(self.rundir).run_file)
        self.interval = (checkpoint_interval if checkpoint_interval is not None
                         else cfg.run.checkpoint_interval)
        self.engine = None
        # scene state (checkpointed in meta)
        self.stage = "build"
        self.s_q1 = None  # first step of the q1 stage
        self.s_zero = None  # step of t = 0
        self.s_sample0 = None  # first step of sampling
        self.sampling = False
        self.snap_index = 0
        self.next_snap = None
        self.steady: dict | None = None
        self.n_removed = 0
        self.n_lost = 0
        self.health = {"max_speed": 0.0, "max_overlap": 0.0}
        self.wall_used = 0.0
        self.complete = False
        self.previous = 0  # the previous event step
        self._buf_fields: list = []
        self._buf_feed: list = []
        self._buf_static: list = []
        self._signal = None
        self._ckpt_due = False
        self.steady_due = False
        self.cost = CostModel()
        self._last_ckpt = _time.monotonic()

    # --- helpers ------------------------------------------------------------------------
    @property
    def root(self) -> bool:
        """This process writes the run directory (rank 0)."""
        return self.engine is None or self.engine.is_root

    def log(self, msg: str) -> None:
        if self.root:
            append_log(self.rundir, msg, self.log_prefix)

    @property
    def step(self) -> int:
        return self.engine.step

    def study_time(self, step: int | None = None) -> float:
        """t (s) of a step; NaN before the origin is known (fill stage)."""
        s = self.step if step is None else step
        if self.s_zero is None:
            return float("nan")
        return (s - self.s_zero) * self.dt

    def when(self) -> str:
        """Where the run is, for a message: "t = 1.25 s", or before the time origin is
        known (building, relaxing, filling) the engine time of the preparation."""
        t = self.study_time()
        if math.isfinite(t):
            return f"t = {t:.4g} s"
        return f"{self.engine.time:.4g} s into the preparation ({self.stage})"

    @property
    def s_end(self) -> int | None:
        return None if self.s_zero is None else self.s_zero + self.n_main

    def feed_time(self) -> float:
        """The feed's time axis: study time from q1 on, engine time before."""
        return self.study_time() if self.stage in ("q1", "main") else self.engine.time

    @property
    def stream(self):
        """The feed's ballistic stream (:mod:`.ballistic`), or None."""
        return getattr(self.feed, "stream", None)

    def gather(self, names, region=None, in_flight: bool = True) -> dict:
        """The engine's particles (``names``, id order), with the feed's in-flight
        particles at this step (unless ``in_flight`` is False): the particles a run
        without the ballistic stream has in its engine."""
        st = self.stream
        if not (in_flight and st is not None and st.n):
            return self.engine.gather(names, region=region)
        data = self.engine.gather(tuple(dict.fromkeys((*names, "ids"))), region=region)
        st.advance_to(self.step)
        data = st.merge(data, names, region)
        return {k: data[k] for k in names}

    def gather_all(self, in_flight: bool = True) -> dict:
        from ..engines import PARTICLE_FIELDS

        return self.gather(PARTICLE_FIELDS, in_flight=in_flight)

    @property
    def n_in_flight(self) -> int:
        st = self.stream
        return 0 if st is None else st.n

    def remove_particles(self, ids) -> None:
        """Remove particles by id from the engine or the in-flight stream."""
        ids = np.asarray(ids, dtype=np.int64)
        st = self.stream
        if st is not None and st.n:
            flying = np.isin(ids, st.ids)
            st.discard(ids[flying])
            ids = ids[~flying]
        if ids.size:
            self.engine.remove_particles(ids)

    @staticmethod
    def particle_record(data: dict, rows=None) -> dict:
        """The run store's particle record (ids, radius, position, velocity,
        angular_velocity, frozen) of gathered arrays (all, or ``rows``)."""
        sel = slice(None) if rows is None else rows
        return {"ids": data["ids"][sel], "radius": data["radius"][sel],
                "position": data["position"][sel], "velocity": data["velocity"][sel],
                "angular_velocity": data["angular_velocity"][sel],
                "frozen": data["frozen"][sel].astype(np.uint8)}

    # --- creation -----------------------------------------------------------------------
    def store_attrs(self) -> dict:
        cfg, p = self.cfg, self.cfg.preparation
        ct = self.sched.change_times()
        return {
            "width": self.W, "gap": self.T, "phi_bar": cfg.feeder.phi_bar,
            "t_change": float(ct[0]) if ct.size else 0.0,
            "feed_zone_width": cfg.geometry.feed_zone_width, "height": self.H,
            "q1": self.sched.initial_rate, "q2": self.sched.final_rate,
            "diameter": cfg.particles.diameter, "dt": self.dt, "seed": cfg.run.seed,
            "preparation": p.method, "static_bed": int(cfg.static_bed.enabled),
            "complete": 0, "config": json.dumps(to_toml_dict(cfg)),
            "provenance": to_json(provenance(config=to_toml_dict(cfg), seed=cfg.run.seed)),
        }

    def start_new(self) -> None:
        """Build the initial particles and the engine; create run.h5."""
        pos, rad, stage, msg = self.feed.initial()
        self.setup.initial_position, self.setup.initial_radius = pos, rad
        self.engine = self.engine_type.create(self.setup, **self.engine_options)
        self.align_to_engine()
        self.previous = self.step
        if self.root:
            attrs = dict(self.store_attrs(), **getattr(self.engine, "store_attrs", {}))
            sp, ss = self.sampler.grid, self.sampler.sgrid
            self.store.create(attrs, ss.x, sp.x, sp.z, self.cfg.sampling.window,
                              self.cfg.sampling.interval)
        fixed = self.feed.fixed_steps
        if fixed is not None:
            self.s_zero = fixed["s_zero"]
            self.s_sample0 = fixed["s_sample0"]
        self.stage = stage
        self.log(msg)
        if fixed is not None:
            self.feed.insert(self.engine, self.step, self.feed_time())
        if stage == "relax" and self.feed.stage_end("relax") <= self.step:
            self.begin_q1()

    def align_to_engine(self) -> None:
        """Snapshot steps on the engine's event stride (as its dumps are)."""
        k = self.engine.event_stride
        si = self.cfg.sampling.snapshot_interval
        if k > 1 and si:
            self.n_snap = steps_on_stride(si, self.dt, k)

    def begin_q1(self) -> None:
        fixed = self.feed.fixed_steps
        self.stage = "q1"
        self.s_q1 = fixed["s_q1"] if fixed else self.step
        self.s_zero = fixed["s_zero"] if fixed else self.s_q1 + self.n_prep
        t = self.study_time()
        self.feed.begin_q1(self.engine.time, t)
        if self.cfg.sampling.sample_preparation and not fixed:
            self.begin_sampling()
        flying = f" (+{self.n_in_flight} in flight)" if self.n_in_flight else ""
        self.log(f"q1 stage: feeding at {self.sched.rate(t) * 1e4:.4g} cm^2/s from t = "
                 f"{t:.4g} s, {self.engine.counters()['live']} particles{flying}")

    def begin_sampling(self) -> None:
        self.s_sample0 = self.step
        self.sampling = True
        self.sampler.reset()
        self.next_snap = self.step

    def begin_main(self) -> None:
        self.stage = "main"
        if not self.sampling:
            self.begin_sampling()
        self.steady_due = True
        # checkpoint once every event of this step has run (a checkpoint taken in the
        # middle of a step's events would lose the rest of them on resume)
        self._ckpt_due = True

    # --- triggers -----------------------------------------------------------------------
    def sample_base(self) -> int:
        return self.s_sample0 if self.sampling else 0

    def stage_trigger(self):
        """The steps at which the stage may change (the end of relax or the latest end of
        the fill, the start of sampling, t = 0, the end of the run)."""
        steps = [self.feed.stage_end(self.stage)]
        if not self.sampling and self.s_sample0 is not None:
            steps.append(self.s_sample0)
        if self.s_zero is not None:
            if self.stage == "q1":
                steps.append(self.s_zero)
            steps.append(self.s_end)
        steps = [On(x) for x in steps if x is not None]
        return Or(*steps) if steps else None

    def sample_trigger(self):
        return Periodic(self.n_sample, self.sample_base())

    def skip_trigger(self):
        return Periodic(self.n_skip) if self.cfg.static_bed.enabled else None

    def snapshot_trigger(self):
        return On(self.next_snap) if self.next_snap is not None else None

    def triggers(self) -> dict:
        """The triggers as the scene's state is now (:mod:`heapflow.dem.triggers`; None:
        not scheduled): the stage changes' and those of the step plan's triggered
        operations (:data:`heapflow.heap.plan.STEP_PLAN`)."""
        return {"stage": self.stage_trigger(), **plan_triggers(self)}

    def next_event(self) -> int:
        """The next step at which an operation's trigger may fire, rounded up to the
        engine's event stride (an engine with a stride > 1 also stops at every stride
        boundary: its insertion batches), and never past the end of the run."""
        s = self.step
        trig = list(self.triggers().values())
        k = self.engine.event_stride
        if k > 1:
            trig.append(Periodic(k))
        nxt = min(n for n in (t.next(s) for t in trig if t is not None) if n is not None)
        if k > 1:
            nxt = -(-nxt // k) * k
            if self.s_end is not None:
                nxt = min(nxt, self.s_end)
        return nxt

    def run_events(self) -> None:
        """The step plan at this event step (:func:`heapflow.heap.plan.run_plan`), then
        this step becomes the previous event step."""
        run_plan(self)
        self.previous = self.step

    def stage_changes(self, s: int) -> None:
        end = self.feed.stage_end(self.stage)
        if self.stage == "relax" and s >= end:
            self.begin_q1()
        if self.stage == "fill" and s >= end:
            err = self.feed.fill_timeout()
            if err is not None:
                raise err
            self.begin_q1()
        if not self.sampling and self.s_sample0 is not None and s >= self.s_sample0:
            self.begin_sampling()
        if self.stage == "q1" and s >= self.s_zero:
            self.begin_main()

    # --- operations ---------------------------------------------------------------------
    def sample(self) -> None:
        data = self.check_health(self.gather(("ids", "position", "velocity", "radius")))
        pos, vel, rad = data["position"], data["velocity"], data["radius"]
        if self.sampling and self.step > self.s_sample0:
            h = self.sampler.sample(pos, vel, rad)
            t = self.study_time()
            self._buf_feed.append(self.feed.record(t, self.step))
            if self.sampler.n_samples >= self.n_window:
                hw, u, phi = self.sampler.close_window()
                self._buf_fields.append((t - 0.5 * self.n_window * self.n_sample * self.dt,
                                         hw, u, phi))
        else:
            h = self.sampler.surface_height(pos, rad)
            self.sampler.last_surface = h
        self.feed.observe_surface(h, self.sampler.sgrid.x)
        if self.stage == "fill" and self.feed.fill_done(h):
            self.log(f"the heap reached the endwall at engine time {self.engine.time:.4g} s")
            self.begin_q1()

    def check_health(self, data: dict) -> dict:
        """Lost particles (``run.lost``), the largest speed, and at each window's end the
        largest overlap; returns ``data`` without the particles removed as lost."""
        from .health import largest_overlap, largest_speed, lost_particles

        lost = lost_particles(data["ids"], data["position"], data["velocity"],
                              data["radius"], (self.W, self.T, self.H))
        if lost.rows.size:
            policy = self.cfg.run.lost
            if policy == "error":
                raise SimulationError(
                    f"step {self.step} ({self.when()}): {lost.reasons[0]}"
                    f"{f' (and {lost.rows.size - 1} more)' if lost.rows.size > 1 else ''}; "
                    "the run stops (run.lost = \"error\"); the last checkpoint is kept")
            self.remove_particles(data["ids"][lost.rows])
            self.n_lost += int(lost.rows.size)
            if policy == "warn":
                for reason in lost.reasons:
                    self.log(f"lost at step {self.step}: {reason}; removed")
            keep = np.ones(data["ids"].size, dtype=bool)
            keep[lost.rows] = False
            data = {k: v[keep] for k, v in data.items()}
        self.health["max_speed"] = max(self.health["max_speed"],
                                       largest_speed(data["velocity"]))
        if self.sampling and self.sampler.n_samples + 1 >= self.n_window:
            before = self.health["max_overlap"]
            self.health["max_overlap"] = max(
                before, largest_overlap(data["position"], data["radius"]))
            if before <= OVERLAP_WARNING < self.health["max_overlap"]:
                self.log("warning: " + overlap_warning(self.health["max_overlap"],
                                                       self.study_time()))
        return data

    def classify(self, data: dict, surface):
        return classify_with_config(self.cfg, data["position"], data["velocity"],
                                    data["angular_velocity"], data["radius"],
                                    data["frozen"], self.sampler.sgrid.x, surface)

    def skip_static_bed(self) -> None:
        """Freeze the buried bed at rest, release frozen particles near the surface and
        move the deep frozen bed to run.h5's /static record (heap.skipping's rules)."""
        surface = self.sampler.last_surface
        if not np.isfinite(surface).any():
            return
        data = self.gather_all(in_flight=False)  # in flight: never at rest in the bed
        freeze, release, remove = self.classify(data, surface)
        if remove.any():
            rows = np.flatnonzero(remove)
            rec = self.particle_record(data, rows)
            rec["time_removed"] = np.full(rows.size, self.feed_time())
            self._buf_static.append(rec)
            self.sampler.add_static(rec["position"], rec["radius"])
            self.engine.remove_particles(rec["ids"])
            self.n_removed += rows.size
            keep = ~remove
            data = {k: v[keep] for k, v in data.items()}
            freeze, release, _ = self.classify(data, surface)
        if freeze.any():
            self.engine.freeze(data["ids"][freeze], True)
        if release.any():
            self.engine.freeze(data["ids"][release], False)

    def snapshot(self) -> None:
        data = self.gather_all()  # collective on an MPI engine: every rank gathers
        # the contact forces where the engine offers them (collective too)
        contacts = (self.engine.contacts() if self.cfg.sampling.contacts
                    and hasattr(self.engine, "contacts") else None)
        if not self.root:
            return
        self.store.write_snapshot(self.snap_index, self.study_time(), self.step,
                                  self.particle_record(data), contacts=contacts)
        self.snap_index += 1

    def check_steady(self) -> dict:
        """The steady-state check over the last ``preparation.steady_window`` before t = 0
        (recorded in run.h5's /steady_state attributes and the log)."""
        from .steady import steady_state_from_store

        self.flush()
        if not self.root:
            return {"ok": None, "reason": "checked on rank 0"}
        p = self.cfg.preparation
        q1 = float(self.sched.rate(self.study_time(self.s_q1)))
        res, attrs, msg = steady_state_from_store(
            self.store.path, q1, self.W, self.cfg.geometry.feed_zone_width, p.steady_window,
            p.steady_tolerance, bin_width=self.cfg.sampling.surface_bin)
        self.log(msg)
        if res is None:
            return {"ok": False, "reason": msg}
        self.store.set_attrs("steady_state", **attrs)
        if not res["ok"] and p.require_steady:
            raise HeapflowError(f"preparation: {msg}")
        return res

    # --- output and checkpoints ---------------------------------------------------------
    def flush(self) -> None:
        """Write the buffered field rows, feed accounting and static records."""
        if self.root:
            append_buffered(self.store, self._buf_fields, self._buf_feed, self._buf_static)
        self._buf_fields, self._buf_feed, self._buf_static = [], [], []

    def meta(self) -> dict:
        return {
            "engine": self.engine.name, "stage": self.stage, "s_q1": self.s_q1,
            "s_zero": self.s_zero, "s_sample0": self.s_sample0, "sampling": self.sampling,
            "snap_index": self.snap_index, "next_snap": self.next_snap,
            "n_removed": self.n_removed, "n_lost": self.n_lost, "health": self.health,
            "steady": self.steady, "complete": self.complete,
            "counters": self.store.counters() if self.root else {},
            "wall_used": self.wall_used, "step": self.step, "previous": self.previous,
            **self.feed.state(),
        }

    def checkpoint_file(self) -> Path:
        return RunDir(self.rundir).checkpoint(self.engine_type.checkpoint_file)

    def checkpoint(self) -> None:
        self.flush()
        ckdir = RunDir(self.rundir).checkpoints
        if self.root:
            ckdir.mkdir(parents=True, exist_ok=True)
            self.store.sync()  # run.h5 holds every row the checkpoint counts
            check_free_space(ckdir, self.checkpoint_size(), "the next checkpoint")
        self.engine.agree_max(0.0)  # every rank: the folder exists
        arrays, engine_meta = self.engine.save(ckdir)
        if self.root:
            heap = {**self.sampler.state_arrays(), **self.feed.state_arrays()}
            write_checkpoint(self.checkpoint_file(), arrays, heap,
                             dict(self.meta(), engine_meta=engine_meta))
        self._last_ckpt = _time.monotonic()
        self._ckpt_due = False

    def checkpoint_size(self) -> int:
        """Bytes the next checkpoint needs (the last one's size, or an estimate of ~400
        bytes per particle), with a margin."""
        path = self.checkpoint_file()
        last = path.stat().st_size if path.is_file() else 0
        n = self.engine.counters()["live"] if self.engine is not None else 0
        return int(1.5 * max(last, 400 * n)) + (1 << 20)

    def restore(self) -> None:
        path = self.checkpoint_file()
        arrays, heap, meta, note = read_latest_checkpoint(path)
        if note:
            self.log(note)
        reads = getattr(self.engine_type, "reads", (self.engine_type.name,))
        if meta.get("engine", "numba") not in reads:
            raise DataFileError(f"{path}: the checkpoint is not a {self.engine_type.name} "
                                "checkpoint")
        diffs = physics_differences(self.setup, arrays)
        if diffs:
            raise DataFileError(f"{path}: the checkpoint's physics is not the config's "
                                f"({diffs[0]}{'; and more' if len(diffs) > 1 else ''}); it "
                                "belongs to another run; use --overwrite to start over")
        self.engine = self.engine_type.restore(self.setup, path.parent, arrays,
                                               meta.get("engine_meta", {}),
                                               **self.engine_options)
        self.align_to_engine()
        self.sampler.load_state(heap)
        for k in ("stage", "s_q1", "s_zero", "s_sample0", "snap_index", "next_snap",
                  "n_removed", "steady", "complete", "wall_used"):
            setattr(self, k, meta[k])
        self.sampling = bool(meta.get("sampling", self.s_sample0 is not None))
        self.previous = int(meta.get("previous", self.step))
        self.n_lost = int(meta.get("n_lost", 0))
        self.health = dict(meta.get("health", self.health))
        self.feed.load_state(meta, self.step, heap)
        if self.feed.note:
            self.log(self.feed.note)
        if self.root and not self.store.path.is_file():
            raise DataFileError(f"{self.store.path}: missing; cannot resume (use --overwrite)")
        if self.complete:
            return
        if self.root:
            repaired = self.store.repair()
            if repaired:
                self.store.rewrite(meta["counters"])
                self.log(f"resume: {repaired}; rewrote it with the rows of the checkpoint")
            note = self.store.truncate(meta["counters"])
            if note:
                self.log(f"resume: {note}")
            if self.store.appends_compressed():
                # a run started before appends were left uncompressed (io.store)
                self.store.expand()
                self.log("resume: rewrote run.h5 with uncompressed appendable datasets "
                         "(rows before a checkpoint then survive a kill during an append)")
        self.log(f"resumed from the checkpoint at step {self.step} (stage {self.stage})")

    def extend(self) -> None:
        """Continue a complete run to the (longer) ``run.duration`` of its config."""
        self.complete = False
        if self.root:
            self.store.expand()  # appendable without compression again (io.store)
            self.store.set_attrs(complete=0)
        self.log(f"extending the run from t = {self.study_time():.4g} s to "
                 f"{self.cfg.run.duration:.4g} s after the change")

    # --- the loop -----------------------------------------------------------------------
    def _on_signal(self, signum, frame):
        self._signal = signum

    def run(self) -> None:
        """Run to the end (or to a signal: checkpoint, then :class:`RunInterrupted`)."""
        old = {}
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(ValueError):  # not in the main thread
                old[sig] = signal.signal(sig, self._on_signal)
        try:
            self.loop()
        finally:
            for sig, h in old.items():
                signal.signal(sig, h)

    def loop(self) -> None:
        t_wall = _time.monotonic()
        self._last_ckpt = t_wall
        while not self.complete:
            if self.s_end is not None and self.step >= self.s_end:
                self.finish()
                break
            self.engine.advance(self.next_event() - self.step)
            now = _time.monotonic()
            self.wall_used += now - t_wall
            t_wall = now
            self.run_events()
            c = self.engine.counters()
            self.cost.update(self.step, c["live"] - c["frozen"], now)
            if self.progress is not None and self.root:
                self.progress(self)
            # collective decisions: a signal on any rank, or rank 0's wall clock
            due = self._ckpt_due or (self.root and now - self._last_ckpt >= self.interval)
            flag = self.engine.agree_max(2.0 * (self._signal is not None) + 1.0 * due)
            if flag >= 2.0:
                self.checkpoint()
                name = (signal.Signals(self._signal).name if self._signal is not None
                        else "a signal on another rank")
                self.log(f"stopped by {name} at step {self.step}; checkpoint written")
                raise RunInterrupted(
                    f"stopped by {name} at {self.when()}; checkpoint "
                    f"written in {self.rundir}; continue with --resume")
            if flag >= 1.0:
                self.checkpoint()
                left = self.cost.remaining(self.step, self.s_end, c["live"] - c["frozen"])
                self.log(f"checkpoint at step {self.step} (stage {self.stage}, {self.when()}, "
                         f"{c['live']} live particles); about "
                         f"{format_duration(left)} of wall time to the end")

    def finish(self) -> None:
        # the final snapshot (unless one was just written at this step)
        if self.next_snap is None or self.next_snap != self.step + self.n_snap:
            self.snapshot()
        self.complete = True
        self.flush()
        t = self.study_time()
        tot = self.feed.totals(t, self.step)
        stream = self.feed.stream_summary(self.step)
        if self.root:
            self.store.set_attrs(complete=1, finished=utc_now(), n_removed=self.n_removed,
                                 n_lost=self.n_lost,
                                 max_speed=self.health["max_speed"],
                                 max_overlap=self.health["max_overlap"],
                                 inserted_volume=tot["inserted_volume"],
                                 inserted_count=tot["inserted_count"],
                                 failed_insertions=tot["failed_insertions"],
                                 **(stream or {}))
        self.checkpoint()
        if self.root:
            self.store.compact()  # every dataset compressed, now that nothing is appended
        if stream is not None:
            self.log(stream_line(stream))
        c = self.engine.counters()
        t0 = self.study_time(self.s_q1) if self.s_q1 is not None else 0.0
        target = tot["target_volume"]
        self.log(
            f"done at t = {t:.4g} s: {c['live']} live particles ({c['frozen']} frozen"
            f"{f', {self.n_in_flight} more in flight' if stream is not None else ''}), "
            f"{self.n_removed} in /static; inserted {tot['inserted_count']} particles, "
            f"volume {tot['inserted_volume']:.6g} m^3 of target {target:.6g} m^3 since "
            f"t = {t0:.4g} s (achieved/target "
            f"{tot['inserted_volume'] / max(target, 1e-300):.4f}); {self.n_lost} lost; "
            f"largest speed {self.health['max_speed']:.3g} m/s, largest overlap "
            f"{100 * self.health['max_overlap']:.3g} % of a radius; wall time "
            f"{self.wall_used:.1f} s")

    def close(self) -> None:
        if self.engine is not None:
            self.engine.close()


def stream_line(s: dict) -> str:
    """The log line of the ballistic feed stream's counters
    (:meth:`heapflow.heap.ballistic.BallisticStream.summary`)."""
    return (f"ballistic feed stream: {s['ballistic_handed']} particles handed to the engine "
            f"(near the surface {s['ballistic_handoff_surface']}, near a particle "
            f"{s['ballistic_handoff_particle']}, near a wall {s['ballistic_handoff_wall']}, "
            f"meeting another in flight {s['ballistic_handoff_pair']}), "
            f"{s['ballistic_in_flight']} in flight at the end; in flight at once: at most "
            f"{s['ballistic_max_in_flight']}, on average {s['ballistic_mean_in_flight']:.1f} "
            f"({s['ballistic_particle_steps']} particle-steps off the engine)")


class CostModel:
    """Wall time to the end of a run from the measured cost per live particle-step.

    The cost per active particle-step (frozen particles cost little) and the growth of
    the active count per step are measured between loop iterations and smoothed; the
    remaining cost is the remaining steps times the mean active count the growth predicts
    over them. Refined at every iteration, so that it follows the heap's growth."""

    def __init__(self, smoothing: float = 0.2):
        self.smoothing = float(smoothing)
        self.cost = None  # wall s per active particle-step
        self.growth = 0.0  # active particles per step
        self._last = None

    def update(self, step: int, active: int, wall: float) -> None:
        if self._last is not None:
            s0, a0, w0 = self._last
            ds = step - s0
            if ds > 0 and wall > w0:
                cost = (wall - w0) / (ds * max(0.5 * (a0 + active), 1.0))
                a = self.smoothing
                self.cost = cost if self.cost is None else (1 - a) * self.cost + a * cost
                self.growth = (1 - a) * self.growth + a * (active - a0) / ds
        self._last = (step, active, wall)

    def remaining(self, step: int, end: int | None, active: int) -> float | None:
        """Estimated wall seconds from ``step`` to ``end`` (None: not known yet)."""
        if end is None or self.cost is None:
            return None
        n = max(end - step, 0)
        # the growth is extrapolated over the rest of the run, within a factor 2 of the
        # active count now: static-bed skipping freezes particles in batches, and a batch
        # seen as a steep fall would otherwise send the estimate to zero
        a = max(float(active), 1.0)
        mean_active = min(max(a + 0.5 * self.growth * n, 0.5 * a), 2.0 * a)
        return self.cost * n * mean_active


def format_duration(seconds: float | None) -> str:
    """``1 h 05 min``, ``12 min``, ``40 s``; ``?`` for None."""
    if seconds is None or not math.isfinite(seconds):
        return "?"
    s = int(round(seconds))
    if s >= 3600:
        return f"{s // 3600} h {(s % 3600) // 60:02d} min"
    if s >= 120:
        return f"{s // 60} min"
    return f"{s} s"


def progress_columns():
    """The heap run's progress columns for :func:`heapflow.progress.progress_bar`."""
    return [("stage", "stage {:>5}"), ("t", "t = {:>9}"), ("sps", "{} steps/s"),
            ("parts", "{}"), ("eta", "left ~{}")]


def progress_fields(scene: HeapScene) -> dict:
    """What the progress bar shows of a scene: stage, study time t (from the start on for
    a packed heap; the engine's time with * while a fill runs, whose t = 0 is not known
    yet), steps per second, active/frozen/total particles and the time left (during the
    settling of a packed heap: to the end of the settling)."""
    c = scene.engine.counters()
    sps = scene.engine.steps_per_second
    active = c["live"] - c["frozen"]
    relax_end = scene.feed.stage_end("relax") if scene.stage == "relax" else None
    if scene.s_zero is not None:
        t = f"{scene.study_time():.3f} s"
    elif relax_end is not None:
        # the packed heap's settling: q1 starts at relax_end, t = 0 n_prep steps later
        t = f"{(scene.step - relax_end - scene.n_prep) * scene.dt:.3f} s"
    else:
        t = f"{scene.engine.time:.3f}* (filling; t = 0 not known yet)"
    flying = getattr(scene, "n_in_flight", 0)
    eta = scene.cost.remaining(scene.step, scene.s_end, active)
    eta_text = format_duration(eta)
    if eta is None and relax_end is not None:
        left = scene.cost.remaining(scene.step, relax_end, active)
        eta_text = f"{format_duration(left)} of settling, then the q1 stage"
    return {"stage": scene.stage, "t": t,
            "sps": f"{sps:,.0f}" if math.isfinite(sps) else "-",
            "parts": (f"active {active} / frozen {c['frozen']} / total "
                      f"{c['live'] + scene.n_removed + flying}"
                      + (f" / in flight {flying}" if flying else "")),
            "eta": eta_text}
