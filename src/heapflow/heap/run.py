"""The bounded-heap run: scene, stages, event loop, run directory, checkpoints, resume.

Stages (study time t: t = 0 is the start of the transition, preparation runs at t < 0):

``relax``  (method ``packed``) the built heap settles with the feed off.
``fill``   (method ``fill``) feed at ``preparation.fill_rate`` from an empty box until the
           surface at the endwall reaches ``preparation.base_height``.
``q1``     feed from the schedule for ``preparation.duration`` (t from -duration to 0);
           the steady-state check runs over its last ``steady_window`` seconds.
``main``   feed from the schedule, t from 0 to ``run.duration``.

The scene's operations run between engine calls on step-number triggers (every k steps,
like :class:`heapflow.dem.Periodic`): feed insertion, sampling (fields, surface, feed
accounting), static-bed skipping, snapshots. Checkpoints are written on those boundaries
every ``run.checkpoint_interval`` seconds of wall time, at every stage change, on SIGINT
and SIGTERM and at the end; everything the scene does depends on the step number only, so
a resumed run is bitwise identical to an uninterrupted one. Particles are handled in id
order wherever order matters (binning sums, records), never in the engine's row order.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import math
import os
import shutil
import signal
import time as _time
from pathlib import Path

import numpy as np

from ..config import to_toml_dict, validate, write_toml
from ..errors import ConfigError, DataFileError, HeapflowError
from .checkpoint import checkpoint_path, read_checkpoint, write_checkpoint
from .config import HeapRunConfig, check_config, load_heap_config
from .feeder import FeedInserter
from .prepare import packed_heap
from .sampling import FieldSampler
from .skipping import classify_with_config
from .store import RunStoreWriter, append_buffered

#: Keys of the resolved config that may differ between a run and its resume.
_RESUME_FREE = {("run", "threads"), ("run", "checkpoint_interval")}


class RunInterrupted(HeapflowError):
    """The run stopped on SIGINT/SIGTERM after writing a checkpoint."""


# --------------------------------------------------------------------------------------
# config handling


def resolve_config(config, base_dir: Path | None = None) -> HeapRunConfig:
    """A checked HeapRunConfig from a config object, a dict or a TOML path, with every
    derived default written in (dt, box height, removal depth, feed interval, absolute feed
    table path)."""
    if isinstance(config, str | os.PathLike):
        path = Path(config)
        cfg = load_heap_config(path)
        base_dir = path.parent
    elif isinstance(config, dict):
        cfg = validate(HeapRunConfig, config)
    elif isinstance(config, HeapRunConfig):
        cfg = config.model_copy(deep=True)
    else:
        raise ConfigError(f"config: expected a path, a dict or a HeapRunConfig, got "
                          f"{type(config).__name__}")
    sched = check_config(cfg, base_dir=base_dir)
    data = to_toml_dict(cfg)
    if data["feed"]["kind"] == "table":
        f = Path(data["feed"]["file"])
        if base_dir is not None and not f.is_absolute():
            data["feed"]["file"] = str((base_dir / f).resolve())
    data["run"]["dt"] = cfg.dt
    data["geometry"]["height"] = cfg.box_height(sched)
    data["static_bed"]["remove_depth"] = cfg.remove_depth
    if data["feeder"].get("interval_steps") is None:
        q_max = sched.max_rate()
        if cfg.preparation.method == "fill" and cfg.preparation.fill_rate is not None:
            q_max = max(q_max, cfg.preparation.fill_rate)
        data["feeder"]["interval_steps"] = FeedInserter.interval_steps(
            cfg.dt, cfg.geometry.gap, cfg.feeder.phi_bar, q_max, cfg.particles.d_min)
    out = validate(HeapRunConfig, data)
    check_config(out)
    return out


def _diff(a, b, prefix=()):
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            yield from _diff(a.get(k), b.get(k), (*prefix, k))
    elif a != b:
        yield prefix


# --------------------------------------------------------------------------------------
# the run


class HeapRun:
    """One bounded-heap run in a run directory. Use :func:`run_heap`."""

    def __init__(self, cfg: HeapRunConfig, rundir: Path, progress: bool = False):
        from .. import dem

        self.dem = dem
        self.cfg = cfg
        self.rundir = Path(rundir)
        self.progress = progress
        self.sched = cfg.schedule()
        g, c = cfg.geometry, cfg.contact
        self.W, self.T, self.H = g.width, g.gap, cfg.box_height(self.sched)
        self.dt = cfg.dt
        self.material = dem.Material(
            collision_time=c.collision_time, restitution=c.restitution, friction=c.friction,
            friction_wall=c.wall_friction, stiffness_ratio=c.tangential_stiffness_ratio,
            density=cfg.particles.density)
        s = cfg.sampling
        self.n_insert = int(cfg.feeder.interval_steps)
        self.n_sample = max(1, int(round(s.interval / self.dt)))
        self.n_window = max(1, int(round(s.window / s.interval)))
        self.n_skip = max(1, int(round(cfg.static_bed.interval / self.dt)))
        self.n_snap = int(round(s.snapshot_interval / self.dt)) if s.snapshot_interval else 0
        self.n_relax = int(round(cfg.preparation.relax_time / self.dt))
        self.n_prep = int(round(cfg.preparation.duration / self.dt))
        self.n_main = int(round(cfg.run.duration / self.dt))
        self.n_fill_max = int(round(cfg.preparation.fill_max_time / self.dt))
        self.sampler = FieldSampler(self.W, self.H, self.T, cfg.feeder.phi_bar, s.dx, s.dz,
                                    s.surface_bin, cfg.particles.diameter, s.surface_fraction)
        self.rng = np.random.Generator(np.random.PCG64(cfg.run.seed))
        fd = cfg.feeder
        self.feeder = FeedInserter(
            g.feed_zone_width, self.T, fd.phi_bar, cfg.particles.diameter,
            cfg.particles.polydispersity, fd.drop_height, fd.slab_thickness,
            fd.insertion_speed, self.rng, z_max=self.H - cfg.particles.d_max)
        self.store = RunStoreWriter(self.rundir / "run.h5")
        self.sim = None
        # scene state (checkpointed in meta)
        self.stage = "build"
        self.s_q1 = None  # first step of the q1 stage
        self.s_zero = None  # step of t = 0
        self.s_sample0 = None  # first step of sampling
        self.snap_index = 0
        self.next_snap = None
        self.steady: dict | None = None
        self.n_removed = 0
        self.wall_used = 0.0
        self.complete = False
        self._buf_fields: list = []
        self._buf_feed: list = []
        self._buf_static: list = []
        self._signal = None
        self._ckpt_due = False
        self._last_ckpt = _time.monotonic()

    # --- helpers ----------------------------------------------------------------------
    def log(self, msg: str) -> None:
        stamp = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M:%S")
        with open(self.rundir / "log.txt", "a") as fh:
            fh.write(f"{stamp}  {msg}\n")

    @property
    def step(self) -> int:
        return self.sim.step

    def study_time(self, step: int | None = None) -> float:
        """t (s) of a step; NaN before the origin is known (fill stage)."""
        s = self.step if step is None else step
        if self.s_zero is None:
            return float("nan")
        return (s - self.s_zero) * self.dt

    @property
    def s_end(self) -> int | None:
        return None if self.s_zero is None else self.s_zero + self.n_main

    def _walls(self):
        P = self.dem.PlaneWall
        W, T, H = self.W, self.T, self.H
        return [
            P((0, 0, 0), (0, 0, 1), name="bottom"),
            P((0, 0, 0), (1, 0, 0), name="left"),
            P((W, 0, 0), (-1, 0, 0), name="endwall"),
            P((0, 0, 0), (0, 1, 0), name="back"),
            P((0, T, 0), (0, -1, 0), name="front"),
            P((0, 0, H), (0, 0, -1), name="ceiling"),
        ]

    def _sorted(self):
        """Live particles in id order: (order, state)."""
        st = self.sim.state
        return np.argsort(st.ids, kind="stable"), st

    def _particles(self, order, st) -> dict:
        return {
            "ids": st.ids[order].copy(), "radius": st.radius[order].copy(),
            "position": st.position[order].copy(), "velocity": st.velocity[order].copy(),
            "angular_velocity": st.angular_velocity[order].copy(),
            "frozen": st.frozen[order].astype(np.uint8),
        }

    # --- creation ---------------------------------------------------------------------
    def start_new(self) -> None:
        cfg = self.cfg
        state = self.dem.State()
        self.sim = self.dem.Simulation(state, self.material, self._walls(), dt=self.dt)
        p = cfg.preparation
        attrs = {
            "width": self.W, "gap": self.T, "phi_bar": cfg.feeder.phi_bar,
            "t_change": float(self.sched.change_times()[0]) if self.sched.change_times().size
            else 0.0,
            "feed_zone_width": cfg.geometry.feed_zone_width, "height": self.H,
            "q1": self.sched.initial_rate, "q2": self.sched.final_rate,
            "diameter": cfg.particles.diameter, "dt": self.dt, "seed": cfg.run.seed,
            "preparation": p.method, "static_bed": int(cfg.static_bed.enabled),
            "complete": 0, "config": json.dumps(to_toml_dict(cfg)),
        }
        sp, ss = self.sampler.grid, self.sampler.sgrid
        self.store.create(attrs, ss.x, sp.x, sp.z, cfg.sampling.window, cfg.sampling.interval)
        if p.method == "packed":
            from .prepare import lattice_fraction

            c = lattice_fraction(self.T, cfg.particles.diameter, cfg.particles.polydispersity)
            c = min(1.0, c / cfg.feeder.phi_bar)
            pos, rad = packed_heap(self.W, self.T, cfg.particles.diameter,
                                   cfg.particles.polydispersity, p.angle, p.base_height,
                                   self.rng, compaction=c)
            order = np.lexsort((pos[:, 1], pos[:, 0], pos[:, 2]))
            self.sim.add_particles(pos[order], rad[order], density=cfg.particles.density)
            h_left = p.base_height + self.W * math.tan(math.radians(p.angle))
            self.feeder.set_surface(h_left)
            self.stage = "relax"
            self.log(f"built a packed heap of {len(rad)} particles (alpha = {p.angle} deg, "
                     f"h at the endwall {p.base_height} m)")
        else:
            self.feeder.set_surface(0.0)
            self.stage = "fill"
            rate = p.fill_rate if p.fill_rate is not None else self.sched.initial_rate
            self.feeder.switch(0.0, rate)
            self.log(f"filling an empty box at {rate * 1e4:.4g} cm^2/s")
        if self.n_relax == 0 and self.stage == "relax":
            self._begin_q1()

    def _begin_q1(self) -> None:
        self.stage = "q1"
        self.s_q1 = self.step
        self.s_zero = self.s_q1 + self.n_prep
        t = self.study_time()
        # the target stays continuous across the switch (fill: engine time axis)
        fd = self.feeder
        if fd.schedule is not None:
            fd.v_base = fd.target_volume(self.sim.time)
        else:
            fd.v_base = fd.inserted_volume
        fd.t_ref, fd.schedule = t, self.sched
        if self.cfg.sampling.sample_preparation:
            self._begin_sampling()
        self.log(f"q1 stage: feeding at {self.sched.rate(t) * 1e4:.4g} cm^2/s from t = "
                 f"{t:.4g} s, {self.sim.state.n} particles")

    def _begin_sampling(self) -> None:
        self.s_sample0 = self.step
        self.sampler.reset()
        self.next_snap = self.step

    # --- events -----------------------------------------------------------------------
    def _next_event(self) -> int:
        s = self.step
        cands = []
        if self.feeder.schedule is not None:
            cands.append((s // self.n_insert + 1) * self.n_insert)
        base = self.s_sample0 if self.s_sample0 is not None else 0
        cands.append(base + ((s - base) // self.n_sample + 1) * self.n_sample)
        if self.cfg.static_bed.enabled:
            cands.append((s // self.n_skip + 1) * self.n_skip)
        if self.next_snap is not None and self.next_snap > s:
            cands.append(self.next_snap)
        if self.stage == "relax":
            cands.append(self.n_relax)
        if self.stage == "fill":
            cands.append(self.n_fill_max)
        if self.s_zero is not None:
            if self.stage == "q1":
                cands.append(self.s_zero)
            cands.append(self.s_end)
        return min(c for c in cands if c > s)

    def _events(self) -> None:
        s = self.step
        cfg = self.cfg
        # stage changes
        if self.stage == "relax" and s >= self.n_relax:
            self._begin_q1()
        if self.stage == "fill" and s >= self.n_fill_max:
            raise HeapflowError(
                f"preparation: the heap did not reach the endwall within fill_max_time = "
                f"{cfg.preparation.fill_max_time} s")
        if self.stage == "q1" and s >= self.s_zero:
            self._begin_main()
        # feed
        if self.feeder.schedule is not None and s % self.n_insert == 0:
            self._insert()
        # sampling
        base = self.s_sample0 if self.s_sample0 is not None else 0
        if (s - base) % self.n_sample == 0:
            self._sample()
        # no skipping while the built heap settles: its compaction must run to the end
        if cfg.static_bed.enabled and s % self.n_skip == 0 and self.stage != "relax":
            self._skip_static_bed()
        if self.next_snap is not None and s >= self.next_snap:
            self._snapshot()
            self.next_snap = s + self.n_snap if self.n_snap else None

    def _feed_time(self) -> float:
        return self.study_time() if self.stage in ("q1", "main") else self.sim.time

    def _insert(self) -> None:
        st = self.sim.state
        pos, vel, rad = self.feeder.insert(self._feed_time(), st.position, st.radius)
        if rad.size:
            self.sim.add_particles(pos, rad, velocity=vel, density=self.cfg.particles.density)

    def _sample(self) -> None:
        order, st = self._sorted()
        pos, vel, rad = st.position[order], st.velocity[order], st.radius[order]
        if self.s_sample0 is not None and self.step > self.s_sample0:
            h = self.sampler.sample(pos, vel, rad)
            t = self.study_time()
            self._buf_feed.append((t, self.feeder.target_volume(t),
                                   self.feeder.inserted_volume, self.feeder.inserted_count))
            if self.sampler.n_samples >= self.n_window:
                hw, u, phi = self.sampler.close_window()
                self._buf_fields.append((t - 0.5 * self.n_window * self.n_sample * self.dt,
                                         hw, u, phi))
        else:
            h = self.sampler.surface_height(pos, rad)
            self.sampler.last_surface = h
        xs = self.sampler.sgrid.x
        left = h[(xs < self.cfg.geometry.feed_zone_width) & np.isfinite(h)]
        if left.size:
            self.feeder.set_surface(float(left.max()))
        if self.stage == "fill":
            end = h[-2:] if h.size > 1 else h
            if np.isfinite(end).all() and end.min() >= self.cfg.preparation.base_height:
                self.log(f"the heap reached the endwall at engine time {self.sim.time:.4g} s")
                self._begin_q1()

    def _classify_static_bed(self, surface):
        st = self.sim.state
        return classify_with_config(self.cfg, st.position, st.velocity, st.angular_velocity,
                                    st.radius, st.frozen, self.sampler.sgrid.x, surface)

    def _skip_static_bed(self) -> None:
        surface = self.sampler.last_surface
        if not np.isfinite(surface).any():
            return
        st = self.sim.state
        freeze, release, remove = self._classify_static_bed(surface)
        if remove.any():
            rows = np.flatnonzero(remove)
            rows = rows[np.argsort(st.ids[rows], kind="stable")]
            rec = self._particles(rows, st)
            t = self._feed_time()
            rec["time_removed"] = np.full(rows.size, t)
            self._buf_static.append(rec)
            self.sampler.add_static(rec["position"], rec["radius"])
            self.sim.remove_particles(st.ids[rows])
            self.n_removed += rows.size
            freeze, release, _ = self._classify_static_bed(surface)
        if freeze.any():
            self.sim.freeze(freeze, True)
        if release.any():
            self.sim.freeze(release, False)

    def _snapshot(self) -> None:
        order, st = self._sorted()
        t = self.study_time()
        self.store.write_snapshot(self.snap_index, t, self.step, self._particles(order, st))
        self.snap_index += 1

    def _begin_main(self) -> None:
        self.flush()
        self.steady = self._check_steady()
        self.stage = "main"
        if self.s_sample0 is None:
            self._begin_sampling()
        # checkpoint once every event of this step has run (a checkpoint taken in the
        # middle of a step's events would lose the rest of them on resume)
        self._ckpt_due = True

    def _check_steady(self) -> dict:
        from .steady import steady_state_from_store

        p = self.cfg.preparation
        q1 = float(self.sched.rate(self.study_time(self.s_q1)))
        res, attrs, msg = steady_state_from_store(
            self.store.path, q1, self.W, self.cfg.geometry.feed_zone_width, p.steady_window,
            p.steady_tolerance, bin_width=self.cfg.sampling.surface_bin)
        if res is None:
            self.log(msg)
            return {"ok": False, "reason": msg}
        self.store.set_attrs("steady_state", **attrs)
        self.log(msg)
        if not res["ok"]:
            if p.require_steady:
                raise HeapflowError(f"preparation: {msg}")
        return res

    # --- output and checkpoints -------------------------------------------------------
    def flush(self) -> None:
        """Write the buffered field rows, feed accounting and static records."""
        append_buffered(self.store, self._buf_fields, self._buf_feed, self._buf_static)
        self._buf_fields, self._buf_feed, self._buf_static = [], [], []

    def meta(self) -> dict:
        return {
            "stage": self.stage, "s_q1": self.s_q1, "s_zero": self.s_zero,
            "s_sample0": self.s_sample0, "snap_index": self.snap_index,
            "next_snap": self.next_snap, "n_removed": self.n_removed,
            "steady": self.steady, "complete": self.complete,
            "feeder": self.feeder.state(), "rng": self.rng.bit_generator.state,
            "counters": self.store.counters(), "wall_used": self.wall_used,
            "step": self.step,
        }

    def checkpoint(self) -> None:
        self.flush()
        write_checkpoint(checkpoint_path(self.rundir), self.sim.checkpoint_arrays(),
                         self.sampler.state_arrays(), self.meta())
        self._last_ckpt = _time.monotonic()
        self._ckpt_due = False

    def restore(self) -> None:
        engine, heap, meta = read_checkpoint(checkpoint_path(self.rundir))
        self.sim = self.dem.Simulation.from_checkpoint_arrays(engine)
        self.sampler.load_state(heap)
        for k in ("stage", "s_q1", "s_zero", "s_sample0", "snap_index", "next_snap",
                  "n_removed", "steady", "complete", "wall_used"):
            setattr(self, k, meta[k])
        self.rng.bit_generator.state = meta["rng"]
        self.feeder.load_state(meta["feeder"], self.sched)
        if not self.store.path.is_file():
            raise DataFileError(f"{self.store.path}: missing; cannot resume (use --overwrite)")
        if self.complete:
            return
        self.store.truncate(meta["counters"])
        self.log(f"resumed from the checkpoint at step {self.step} (stage {self.stage})")

    def extend(self) -> None:
        """Continue a complete run to the (longer) ``run.duration`` of its config."""
        self.complete = False
        self.store.set_attrs(complete=0)
        self.log(f"extending the run from t = {self.study_time():.4g} s to "
                 f"{self.cfg.run.duration:.4g} s after the change")

    # --- the loop ---------------------------------------------------------------------
    def _on_signal(self, signum, frame):
        self._signal = signum

    def run(self) -> None:
        cfg = self.cfg
        if cfg.run.threads:
            self.dem.set_threads(cfg.run.threads)
        old = {}
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(ValueError):  # not in the main thread
                old[sig] = signal.signal(sig, self._on_signal)
        try:
            with self._progress() as bar:
                self._loop(bar)
        finally:
            for sig, h in old.items():
                signal.signal(sig, h)

    def _loop(self, bar) -> None:
        interval = self.cfg.run.checkpoint_interval
        t_wall = _time.monotonic()
        while not self.complete:
            if self.s_end is not None and self.step >= self.s_end:
                self._finish()
                break
            target = self._next_event()
            self.sim.run(target - self.step)
            now = _time.monotonic()
            self.wall_used += now - t_wall
            t_wall = now
            self._events()
            bar(self)
            if self._signal is not None:
                self.checkpoint()
                name = signal.Signals(self._signal).name
                self.log(f"stopped by {name} at step {self.step}; checkpoint written")
                raise RunInterrupted(
                    f"stopped by {name} at t = {self.study_time():.4g} s; checkpoint written "
                    f"in {self.rundir}; continue with --resume")
            if self._ckpt_due or now - self._last_ckpt >= interval:
                self.checkpoint()

    def _finish(self) -> None:
        order, st = self._sorted()
        # the final snapshot (unless one was just written at this step)
        if self.next_snap is None or self.next_snap != self.step + self.n_snap:
            self._snapshot()
        self.complete = True
        self.flush()
        self.store.set_attrs(complete=1, n_removed=self.n_removed,
                             inserted_volume=self.feeder.inserted_volume,
                             inserted_count=self.feeder.inserted_count,
                             failed_insertions=self.feeder.failed_attempts)
        self.checkpoint()
        t0 = self.study_time(self.s_q1) if self.s_q1 is not None else 0.0
        target = self.feeder.target_volume(self.study_time())
        self.log(
            f"done at t = {self.study_time():.4g} s: {st.n} live particles "
            f"({int(st.frozen.sum())} frozen), {self.n_removed} in /static; inserted "
            f"{self.feeder.inserted_count} particles, volume {self.feeder.inserted_volume:.6g} "
            f"m^3 of target {target:.6g} m^3 since t = {t0:.4g} s "
            f"(achieved/target {self.feeder.inserted_volume / max(target, 1e-300):.4f}); "
            f"wall time {self.wall_used:.1f} s")

    @contextlib.contextmanager
    def _progress(self):
        if not self.progress:
            yield lambda run: None
            return
        from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

        cols = [TextColumn("[bold]{task.fields[stage]:>5}"), BarColumn(),
                TextColumn("t = {task.fields[t]:>8}"), TextColumn("{task.fields[sps]} steps/s"),
                TextColumn("{task.fields[parts]}"), TimeRemainingColumn()]
        with Progress(*cols, transient=False) as prog:
            task = prog.add_task("heap", total=None, stage="", t="", sps="", parts="")
            last = [0.0]

            def update(run):
                now = _time.monotonic()
                if now - last[0] < 0.25:
                    return
                last[0] = now
                st = run.sim.state
                nf = int(st.frozen.sum())
                total = None
                done = run.step
                if run.s_end is not None:
                    total = run.s_end
                sps = run.sim.steps_per_second
                prog.update(
                    task, total=total, completed=done, stage=run.stage,
                    t=(f"{run.study_time():.3f} s" if run.s_zero is not None
                       else f"{run.sim.time:.3f}*"),
                    sps=f"{sps:,.0f}" if math.isfinite(sps) else "-",
                    parts=(f"active {st.n - nf} / frozen {nf} / total "
                           f"{st.n + run.n_removed}"))

            yield update


RUNDIR_ENTRIES = frozenset({"config.toml", "run.h5", "log.txt", "checkpoint"})


def _prepare_rundir(rundir: Path, overwrite: bool,
                    known: frozenset[str] = RUNDIR_ENTRIES) -> None:
    """Make ``rundir`` ready for a new run: refuse a non-empty one unless ``overwrite``;
    then delete only the entries a run writes (``known``), never anything else."""
    if rundir.exists():
        if not rundir.is_dir():
            raise ConfigError(f"{rundir}: exists and is not a directory")
        entries = list(rundir.iterdir())
        if entries and not overwrite:
            raise ConfigError(f"{rundir}: exists; use --resume to continue it or "
                              "--overwrite to start over")
        if entries:
            strange = [e.name for e in entries if e.name not in known
                       and not e.name.startswith(".")]
            if strange and not (rundir / "run.h5").exists():
                raise ConfigError(f"{rundir}: does not look like a run directory (holds "
                                  f"{strange[0]!r}); refusing to overwrite it")
            for e in entries:
                if e.name in known or e.name.startswith(".run.h5") or \
                        e.name.startswith(".config.toml"):
                    if e.is_dir():
                        shutil.rmtree(e)
                    else:
                        e.unlink()
    rundir.mkdir(parents=True, exist_ok=True)


def run_heap(config, rundir, progress: bool = True, resume: bool = False,
             overwrite: bool = False, threads: int | None = None) -> Path:
    """Run the bounded-heap DEM into ``rundir`` and return its path.

    ``config``: a :class:`HeapRunConfig`, a dict (as from TOML) or a TOML path. ``rundir``
    gets ``config.toml`` (resolved), ``run.h5``, ``log.txt`` and ``checkpoint/``. An
    existing non-empty ``rundir`` is refused unless ``resume`` (continue from its
    checkpoint; the config must match the stored one) or ``overwrite`` (start over).
    ``threads`` overrides ``run.threads``. Raises :class:`HeapflowError` subclasses with a
    one-line message on bad input (before anything is written).
    """
    rundir = Path(rundir)
    cfg = resolve_config(config)
    if threads is not None:
        if threads < 1:
            raise ConfigError("--threads: must be >= 1")
        cfg.run.threads = int(threads)
    stored = rundir / "config.toml"
    if resume and rundir.is_dir() and stored.is_file():
        from ..config import read_toml

        old = read_toml(stored)
        new = to_toml_dict(cfg)
        diffs = [".".join(k) for k in _diff(old, new) if tuple(k[:2]) not in _RESUME_FREE]
        longer = False
        if "run.duration" in diffs and set(diffs) <= {"run.duration", "geometry.height"}:
            # a longer run after the change continues the same experiment, in the same box
            longer = float(new["run"]["duration"]) > float(old["run"]["duration"])
            if longer:
                diffs = []
                h_old = float(old["geometry"]["height"])
                if h_old < 0.6 * cfg.needed_height():
                    raise ConfigError(f"{stored}: the box (geometry.height = {h_old:.3g} m) "
                                      "is too low for the longer run; use --overwrite to "
                                      "start over")
                cfg.geometry.height = h_old
        if diffs:
            raise ConfigError(f"{stored}: the config differs from the run's at {diffs[0]}; "
                              "use --overwrite to start over (only run.duration may grow)")
        run = HeapRun(cfg, rundir, progress=progress)
        if checkpoint_path(rundir).is_file():
            run.restore()
            if longer:
                write_toml(cfg, stored,
                           header="heapflow simulate: resolved configuration (SI units)")
                run.store.set_attrs(config=json.dumps(to_toml_dict(cfg)))
                if run.complete:
                    run.extend()
            if run.complete:
                run.log("resume: the run is already complete")
                return rundir
            run.run()
            return rundir
        # no checkpoint yet: start over in place
        _prepare_rundir(rundir, overwrite=True)
    else:
        _prepare_rundir(rundir, overwrite=overwrite)
    write_toml(cfg, stored, header="heapflow simulate: resolved configuration (SI units)")
    run = HeapRun(cfg, rundir, progress=progress)
    run.log(f"new run: W = {cfg.geometry.width} m, T = {cfg.geometry.gap} m, dt = {cfg.dt:g} s,"
            f" seed {cfg.run.seed}")
    run.start_new()
    run.checkpoint()
    run.run()
    return rundir
