"""The bounded-heap scene on LAMMPS (``pair_style granular``, ``fix wall/gran``, MPI).

The same heapflow configuration (:class:`heapflow.heap.config.HeapRunConfig`) runs on
LAMMPS, either

* driven from Python (:func:`run_lammps`, ``heapflow simulate CONFIG --engine lammps -o
  RUNDIR [--np N]``): one rank in-process, or N ranks under ``mpirun`` (every rank runs
  the same driver, rank 0 writes). The run directory is the one our engine writes
  (``config.toml``, ``run.h5`` with the same sampled fields, ``log.txt``, ``checkpoint/``)
  plus ``lammps/`` (the deck, the data file, LAMMPS's log), so ``heapflow analyze`` and
  ``heapflow fit`` work unchanged; or
* as a standalone deck (:mod:`heapflow.backends.lammps_deck`, ``heapflow lammps-deck
  CONFIG -o DIR``): ``in.heap``, ``in.feed``, ``in.resume`` and ``heap.data``, run with
  ``lmp -in in.heap`` (or ``mpirun -np N lmp -in in.heap``) by any LAMMPS with the
  GRANULAR package, no Python.
  It writes dumps (``dump custom ... id type x y z vx vy vz radius omegax omegay omegaz``)
  and restart files with contact history; ``lmp -in in.resume`` continues.

Scene (as :mod:`heapflow.heap`): walls at x = 0 (left), x = W (endwall), y = 0 and y = T
(back, front), z = 0 (bottom) and a ceiling at the box height, all frictional
``fix wall/gran`` planes; contact coefficients per diameter class
(:mod:`.lammps_contact`); the feed replayed from a schedule computed in advance
(:mod:`.lammps_feed`); preparation ``packed`` (the same packed heap as our engine, from
:func:`heapflow.heap.prepare.packed_heap` with the same seed) or ``fill`` (an empty box
fed at the fill rate for the time the predicted heap needs to reach the endwall).

Time line (steps): step 0 is the start (LAMMPS time = study time t, via ``reset_timestep 0
time t0``); the origin t = 0 is at a step that is a whole number of sampling windows, so
windows end on t = 0; batches of ``batch`` steps (the feed interval, a divisor of the
sample interval) carry every event: insertion, samples, window closes, snapshots,
checkpoints.
"""

from __future__ import annotations

import contextlib
import math
import os
import signal
import subprocess
import sys
import time as _time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..config import to_toml_dict, write_toml
from ..errors import ConfigError, DataFileError
from ..feed import FeedSchedule
from ..fixedmath import tan_degrees
from ..heap.feeding import FillThenSchedule, packed_initial_heap
from ..heap.steps import step_counts, steps_on_stride
from ..io.checkpoint import checkpoint_exists
from ..io.rundir import ENTRIES, RunDir, prepare
from ..io.runlog import append_log
from ..units import STANDARD_GRAVITY
from .lammps_contact import DEFAULT_SIZE_CLASSES, contact_coefficients
from .lammps_env import (
    LammpsError,
    first_error_line,
    launcher_command,
    new_lammps,
)
from .lammps_feed import InsertionSchedule, SurfacePrediction, make_schedule
from .lammps_world import World

GRAVITY = STANDARD_GRAVITY
CHECKPOINT_META = "lammps_state.h5"
DUMP_COLUMNS = "id type x y z vx vy vz radius omegax omegay omegaz"
BALANCE = "balance 1.05 shift xz 20 1.02"
DUMP_MODIFY = "pad 10 sort id time yes format float %.12g"
def _largest_divisor_at_most(n: int, cap: int) -> int:
    cap = max(1, min(int(cap), int(n)))
    for k in range(cap, 0, -1):
        if n % k == 0:
            return k
    return 1


# --------------------------------------------------------------------------------------
# the scene


@dataclass
class LammpsScene:
    """Everything the deck and the driver need, derived from a resolved config (SI)."""

    cfg: object
    W: float
    T: float
    H: float
    dt: float
    batch: int
    n_sample: int
    n_window: int
    s_zero: int
    s_q1: int
    s_sample0: int
    s_end: int
    n_snap: int
    s_feed0: int
    feed_schedule: FeedSchedule
    insertion: InsertionSchedule
    insert_step: np.ndarray
    insert_class: np.ndarray
    initial_position: np.ndarray
    initial_radius: np.ndarray
    initial_class: np.ndarray
    coeffs: object
    n_classes: int
    #: static-bed skipping (``static_bed.enabled``) in the Python driver; a standalone
    #: deck has no driver to decide what is frozen and never skips
    skipping: bool = False

    @property
    def t_begin(self) -> float:
        """Study time of step 0 (s)."""
        return -self.s_zero * self.dt

    def time(self, step) -> float:
        """Study time t (s) of a step."""
        return (step - self.s_zero) * self.dt

    @property
    def n_initial(self) -> int:
        return int(self.initial_radius.size)

    @property
    def n_total(self) -> int:
        return self.n_initial + self.insertion.n

    @property
    def window_steps(self) -> int:
        return self.n_sample * self.n_window

    def target_volume(self, t: float) -> float:
        """T phi_bar int q dt since the feed started, at study time t (m^3)."""
        t0 = self.time(self.s_feed0)
        if t <= t0:
            return 0.0
        return self.T * self.insertion.phi_bar * self.feed_schedule.volume(t0, t)

    def inserted_upto(self, step: int) -> int:
        """Number of scheduled particles inserted at batches <= step."""
        return int(np.searchsorted(self.insert_step, step, side="right"))


def build_scene(cfg, n_classes: int = DEFAULT_SIZE_CLASSES) -> LammpsScene:
    """The LAMMPS scene of a resolved heap config (:func:`heapflow.heap.resolve_config`)."""

    if n_classes < 1:
        raise ConfigError("--size-classes: must be >= 1")
    sched = cfg.schedule()
    g, p, c, s, fd, pr = (cfg.geometry, cfg.particles, cfg.contact, cfg.sampling,
                          cfg.feeder, cfg.preparation)
    W, T, H, dt = g.width, g.gap, cfg.box_height(sched), cfg.dt
    steps = step_counts(cfg)
    n_sample, n_window, window_steps = steps.sample, steps.window, steps.window_steps
    # free-fall replay makes the feed exact at any batch length; the batch only bounds the
    # lag of the count of particles present (a batch of the heap's feed interval or 100)
    batch = _largest_divisor_at_most(n_sample, max(cfg.feeder.interval_steps or 1, 100))
    n_prep, n_main = steps.prep, steps.main
    tan_a = tan_degrees(pr.angle)
    rng = np.random.Generator(np.random.PCG64(cfg.run.seed))
    # the same random sequence as the live feed: the feeder draws its first diameter,
    # then the packed heap is built, so both engines start from the same particles
    rng.uniform(1.0 - p.polydispersity, 1.0 + p.polydispersity)
    if pr.method == "packed":
        n_pre = steps.relax + n_prep
        area0 = W * pr.base_height + 0.5 * W * W * tan_a
        pos, rad = packed_initial_heap(cfg, rng)
    else:
        q_f = pr.fill_rate if pr.fill_rate is not None else sched.initial_rate
        if q_f <= 0:
            raise ConfigError("preparation.fill_rate: filling needs a positive rate")
        area_needed = W * pr.base_height + 0.5 * W * W * tan_a
        t_fill = area_needed / q_f
        if t_fill > pr.fill_max_time:
            raise ConfigError(
                f"preparation.fill_max_time: filling at {q_f * 1e4:.3g} cm^2/s needs about "
                f"{t_fill:.3g} s (> {pr.fill_max_time:g} s)")
        n_pre = int(math.ceil(t_fill / dt)) + n_prep
        area0 = 0.0
        pos, rad = np.zeros((0, 3)), np.zeros(0)
    s_zero = int(math.ceil(n_pre / window_steps)) * window_steps
    s_q1 = s_zero - n_prep
    s_end = s_zero + n_main
    if s.sample_preparation:
        s_sample0 = s_zero - (n_prep // window_steps) * window_steps
    else:
        s_sample0 = s_zero
    n_snap = 0
    if s.snapshot_interval:
        # the snapshot period in whole insertion batches (rounded once, from seconds)
        n_snap = steps_on_stride(s.snapshot_interval, dt, batch)

    def t_of(step):
        return (step - s_zero) * dt

    if pr.method == "packed":
        s_feed0 = s_q1
        feed_schedule = sched
    else:
        s_feed0 = 0
        feed_schedule = FillThenSchedule(q_f, t_of(s_q1), sched)
    insertion = make_schedule(
        feed_schedule, t_of(s_feed0), t_of(s_end), gap=T, phi_bar=fd.phi_bar,
        feed_zone_width=g.feed_zone_width, d_min=p.d_min, d_max=p.d_max,
        surface=SurfacePrediction(area0, W, pr.angle), drop_height=fd.drop_height,
        insertion_speed=max(fd.insertion_speed, 1e-3), seed=cfg.run.seed + 1,
    )
    if insertion.n and insertion.z.max() + p.d_max > H:
        raise ConfigError(
            f"geometry.height: {H:.3g} m is below the highest insertion point "
            f"({insertion.z.max():.3g} m); raise it or leave it unset")
    # batch step of each particle: the first batch boundary at or after its time
    rel = (insertion.t - t_of(0)) / dt
    insert_step = (np.ceil(np.round(rel, 6) / batch) * batch).astype(np.int64)
    insert_step = np.maximum(insert_step, 0)
    # particles due after the last batch started come in at the end (step s_end)
    keep = insert_step <= s_end
    if not keep.all():
        ins = insertion
        insertion = InsertionSchedule(t=ins.t[keep], x=ins.x[keep], y=ins.y[keep],
                                      z=ins.z[keep], d=ins.d[keep], v0=ins.v0, gap=ins.gap,
                                      phi_bar=ins.phi_bar, t0=ins.t0)
        insert_step = insert_step[keep]
    coeffs = contact_coefficients(
        p.d_min, p.d_max, p.density, c.collision_time, c.restitution,
        kt_ratio=c.tangential_stiffness_ratio, gt_ratio=0.0, mu=c.friction,
        mu_wall=c.wall_friction, n_classes=n_classes,
    )
    return LammpsScene(
        cfg=cfg, W=W, T=T, H=H, dt=dt, batch=batch, n_sample=n_sample, n_window=n_window,
        s_zero=s_zero, s_q1=s_q1, s_sample0=s_sample0, s_end=s_end, n_snap=n_snap,
        s_feed0=s_feed0, feed_schedule=feed_schedule, insertion=insertion,
        insert_step=insert_step, insert_class=coeffs.classes.classify(insertion.d),
        initial_position=pos, initial_radius=rad,
        initial_class=coeffs.classes.classify(2 * rad), coeffs=coeffs, n_classes=n_classes,
        skipping=bool(cfg.static_bed.enabled),
    )


# --------------------------------------------------------------------------------------
# deck text


def data_file_text(scene: LammpsScene) -> str:
    """``heap.data``: the box, the atom types and the initial heap (atom_style sphere)."""
    p = scene.cfg.particles
    m = p.d_max
    n = scene.n_initial
    lines = [
        "heapflow bounded heap: initial particles (atom_style sphere, units si)",
        "",
        f"{n} atoms",
        f"{scene.n_classes} atom types",
        "",
        f"{-m:.10g} {scene.W + m:.10g} xlo xhi",
        f"{-m:.10g} {scene.T + m:.10g} ylo yhi",
        f"{-m:.10g} {scene.H + m:.10g} zlo zhi",
        "",
    ]
    if n:
        lines += ["Atoms # sphere", ""]
        pos, rad, cls = scene.initial_position, scene.initial_radius, scene.initial_class
        for i in range(n):
            lines.append(
                f"{i + 1} {cls[i] + 1} {2 * rad[i]:.12g} {p.density:.10g} "
                f"{pos[i, 0]:.12g} {pos[i, 1]:.12g} {pos[i, 2]:.12g}"
            )
        lines.append("")
    return "\n".join(lines) + "\n"


def setup_commands(scene: LammpsScene, restart: bool) -> list[str]:
    """Everything after read_data/read_restart: pair, walls, integrator, thermo."""
    cfg = scene.cfg
    co = scene.coeffs
    d_mean = cfg.particles.diameter
    edges = co.classes.edges
    out = [
        f"neighbor {0.25 * d_mean:.6g} bin",
        "neigh_modify delay 0 every 1 check yes",
        "pair_style granular",
    ]
    for line, (i, j) in zip(co.pair_coeff_lines(), _class_pairs(co.classes.n), strict=True):
        cut = 0.5 * (edges[i + 1] + edges[j + 1])
        out.append(f"{line} cutoff {cut:.10g}")
    out += [
        f"timestep {scene.dt:.12g}",
        f"fix gravity all gravity {GRAVITY:.17g} vector 0 0 -1",
    ]
    if scene.skipping:
        # static-bed skipping: the driver sets i_frozen and regroups; "frozen" atoms are
        # not integrated and pairs of two frozen atoms are not listed (a restart file
        # keeps both groups; re-issuing the group commands then adds nothing)
        out += [
            "fix frozen_flag all property/atom i_frozen ghost no",
            "variable frozen_flag atom i_frozen==1",
            "variable removed_flag atom i_frozen==2",
            "group frozen variable frozen_flag",
            "group mobile subtract all frozen",
            "neigh_modify exclude group frozen frozen",
            "fix integrate mobile nve/sphere",
        ]
    else:
        out.append("fix integrate all nve/sphere")
    for k in range(co.classes.n):
        model = co.wall_model(k)
        out += [
            f"group c{k + 1} type {k + 1}",
            f"fix wall_x{k + 1} c{k + 1} wall/gran {model} xplane 0.0 {scene.W:.10g}",
            f"fix wall_y{k + 1} c{k + 1} wall/gran {model} yplane 0.0 {scene.T:.10g}",
            f"fix wall_z{k + 1} c{k + 1} wall/gran {model} zplane 0.0 {scene.H:.10g}",
        ]
    out += [
        # load balance: the heap fills the bottom, the feed stream the left of the box;
        # re-balanced every window by BALANCE (fix balance re-balances at every run's
        # setup, which with short batches costs more than the run)
        BALANCE,
        "thermo_style custom step time atoms ke",
        f"thermo {max(scene.n_sample, 1)}",
        "thermo_modify lost error norm no flush yes",
    ]
    return out


def _class_pairs(n):
    return [(i, j) for i in range(n) for j in range(i, n)]


def head_commands() -> list[str]:
    return [
        "units si",
        "atom_style sphere",
        "atom_modify map array",
        "dimension 3",
        "boundary f f f",
        "newton off",
        "comm_modify vel yes",
        # MPI: never cut across the thin gap; cuts in x and z follow the particles
        "processors * 1 *",
    ]


def insertion_commands(scene: LammpsScene, step: int) -> list[str]:
    """``create_atoms``/``set`` commands of the batch at ``step`` (free-fall states)."""
    lo = int(np.searchsorted(scene.insert_step, step, side="left"))
    hi = int(np.searchsorted(scene.insert_step, step, side="right"))
    if hi <= lo:
        return []
    idx = np.arange(lo, hi)
    pos, vel = scene.insertion.state_at(idx, scene.time(step))
    rho = scene.cfg.particles.density
    out = []
    classes = set()
    for a, k in enumerate(idx):
        c = int(scene.insert_class[k]) + 1
        classes.add(c)
        atom_id = scene.n_initial + 1 + int(k)
        out.append(f"create_atoms {c} single {pos[a, 0]:.12g} {pos[a, 1]:.12g} "
                   f"{pos[a, 2]:.12g} units box")
        out.append(f"set atom {atom_id} diameter {scene.insertion.d[k]:.12g} "
                   f"density {rho:.10g} vx 0 vy 0 vz {vel[a, 2]:.12g}")
    out += [f"group c{c} type {c}" for c in sorted(classes)]
    if scene.skipping:
        out.append("group mobile subtract all frozen")  # adds the new atoms to "mobile"
    return out


def batch_steps(scene: LammpsScene) -> list[int]:
    """Steps at which batches start: 0, batch, 2 batch, ... < s_end."""
    return list(range(0, scene.s_end, scene.batch))


# --------------------------------------------------------------------------------------
# the standalone deck


# --------------------------------------------------------------------------------------
# the engine


_GATHER = {"position": ("x", 1, 3), "velocity": ("v", 1, 3),
           "angular_velocity": ("omega", 1, 3), "radius": ("radius", 1, 1),
           "ids": ("id", 0, 1)}


class LammpsEngine:
    """LAMMPS (``pair_style granular``, ``fix wall/gran``) as an
    :class:`~heapflow.engines.Engine`; every MPI rank builds one, rank 0 writes.

    ``plan`` the :class:`LammpsScene` (contact coefficients per size class, box, batch
    length, sampling steps); ``rundir`` the run directory (``lammps/`` holds the data
    file, LAMMPS's log and dumps). The engine stops only on batch boundaries
    (``event_stride``); LAMMPS's time is the study time t. Static-bed skipping sets the
    per-atom flag ``i_frozen`` and regroups (frozen atoms are not integrated, their pairs
    with each other are not listed); removed atoms leave LAMMPS with their ids kept."""

    name = "lammps"
    checkpoint_file = CHECKPOINT_META

    def __init__(self, plan: LammpsScene, rundir: Path, density: float):
        self.plan = plan
        self.rundir = Path(rundir)
        self.ldir = self.rundir / "lammps"
        self.density = float(density)
        self.dt = plan.dt
        self.event_stride = plan.batch
        self.lmp = None
        self.world = None
        self.step = 0
        self.next_id = plan.n_initial + 1
        self.steps_per_second = float("nan")
        self.frozen = np.zeros(plan.n_total, dtype=bool)  # frozen[id - 1]
        self.removed = np.zeros(plan.n_total, dtype=bool)
        self._pre_needed = True
        self._contact_computes = False  # hf_pid, hf_pf defined (contacts())

    # --- creation -----------------------------------------------------------------------
    @classmethod
    def create(cls, setup, plan: LammpsScene, rundir: Path) -> LammpsEngine:
        """A new LAMMPS run: the box and the setup's initial particles (the plan's, from
        its data file), the contact law, walls, integrator and dumps."""
        from ..io.atomic import atomic_write_text

        eng = cls(plan, rundir, setup.density)
        if not np.array_equal(setup.initial_radius, plan.initial_radius):
            raise ConfigError("lammps: the initial particles differ from the plan's")
        eng.open(append_log=False)
        if eng.is_root:
            atomic_write_text(eng.ldir / "heap.data", data_file_text(plan))
        eng.world.max(0.0)  # the data file exists on every rank's file system
        eng.cmd(f"read_data {eng.ldir / 'heap.data'}")
        eng.cmd(f"reset_timestep 0 time {plan.t_begin:.12g}")
        eng.cmd(setup_commands(plan, restart=False))
        eng.dump_commands()
        eng.log(f"new LAMMPS run on {eng.world.size} rank(s): {plan.n_initial} initial "
                f"particles, {plan.insertion.n} to feed, {plan.n_classes} size classes, "
                f"batches of {plan.batch} steps, t = 0 at step {plan.s_zero}, static-bed "
                f"skipping {'on' if plan.skipping else 'off'}")
        return eng

    @classmethod
    def restore(cls, setup, checkpoint_dir: Path, arrays: dict, meta: dict,
                plan: LammpsScene, rundir: Path) -> LammpsEngine:
        """The run saved by :meth:`save`: LAMMPS's restart file (with contact history)
        and the skipping flags."""
        if int(meta["n_classes"]) != plan.n_classes:
            raise ConfigError(f"--size-classes: the run used {meta['n_classes']} classes")
        restart = inside_checkpoint_dir(checkpoint_dir, meta["restart"])
        if not restart.is_file():
            raise DataFileError(f"{restart}: restart file missing; cannot resume")
        eng = cls(plan, rundir, setup.density)
        eng.open(append_log=True)
        eng.cmd(f"read_restart {restart}")
        eng.cmd(setup_commands(plan, restart=True))
        eng.dump_commands()
        eng.step = int(meta["step"])
        eng.next_id = int(meta["next_id"])
        got = int(eng.lmp.extract_global("ntimestep"))
        if got != eng.step:
            raise DataFileError(f"{restart}: holds step {got}, the checkpoint says {eng.step}")
        eng.frozen = np.asarray(arrays["lammps_frozen"], dtype=bool).copy()
        eng.removed = np.asarray(arrays["lammps_removed"], dtype=bool).copy()
        if plan.skipping and eng.frozen.any():
            eng.apply_frozen()  # the restart keeps the groups; this restores i_frozen
        return eng

    # --- helpers ------------------------------------------------------------------------
    @property
    def is_root(self) -> bool:
        return self.world is None or self.world.rank == 0

    @property
    def time(self) -> float:
        return self.plan.time(self.step)

    @property
    def store_attrs(self) -> dict:
        return {"engine": "lammps", "lammps_size_classes": self.plan.n_classes,
                "lammps_ranks": self.world.size}

    def log(self, msg: str) -> None:
        if self.is_root:
            append_log(self.rundir, msg, "[lammps] ")

    def cmd(self, lines) -> None:
        """Run LAMMPS commands; a LAMMPS error becomes a one-line LammpsError."""
        if isinstance(lines, str):
            lines = [lines]
        for line in lines:
            try:
                self.lmp.command(line)
            except Exception as exc:
                msg = first_error_line(str(exc))
                self.log(f"LAMMPS error at step {self.step}: {msg} (command: {line[:120]})")
                raise LammpsError(f"LAMMPS failed at step {self.step}: {msg}") from None

    def open(self, append_log: bool) -> None:
        """Start LAMMPS (its log in ``lammps/log.lammps``) with the head commands."""
        if self.rundir.exists():
            self.ldir.mkdir(parents=True, exist_ok=True)
        self.lmp = new_lammps()
        self.world = World(self.lmp)
        self.cmd(f"log {self.ldir / 'log.lammps'}{' append' if append_log else ''}")
        self.cmd(head_commands())

    def dump_commands(self) -> None:
        """LAMMPS dumps beside run.h5 (lammps/dump.<step>.lammpstrj), one per snapshot
        interval; a dump at step S holds the particles inserted before S."""
        n, s0 = self.plan.n_snap, self.plan.s_sample0
        if not n:
            return
        self.cmd([f"variable snap_next equal {s0}+{n}*(floor((step-{s0})/{n})+1)",
                  f"dump snap all custom {n} {self.ldir}/dump.*.lammpstrj {DUMP_COLUMNS}",
                  f"dump_modify snap {DUMP_MODIFY} every v_snap_next"])

    def live_ids(self) -> np.ndarray:
        """Ids of the atoms in LAMMPS now (1-based, increasing)."""
        ids = np.arange(1, self.next_id)
        return ids[~self.removed[: ids.size]]

    # --- the interface ------------------------------------------------------------------
    def advance(self, n_steps: int) -> int:
        """Run ``n_steps`` (re-balancing the ranks at every window boundary)."""
        t0 = _time.perf_counter()
        done = 0
        w = self.plan.window_steps
        while done < n_steps:
            if self.step > 0 and self.step % w == 0 and self.world.size > 1:
                self.cmd(BALANCE)
                self._pre_needed = True
            n = min(n_steps - done, w - self.step % w)
            self.cmd(f"run {n} pre {'yes' if self._pre_needed else 'no'} post no")
            self._pre_needed = False
            self.step += n
            done += n
        el = _time.perf_counter() - t0
        self.steps_per_second = done / el if el > 0 else float("inf")
        return done

    def gather(self, names, region=None) -> dict[str, np.ndarray]:
        """Per-atom arrays in atom-id order, the same on every rank (``region``: the
        atoms in that box only, selected after the gather)."""
        if region is not None:
            from ..engines import in_region

            data = self.gather(tuple(dict.fromkeys((*names, "position"))))
            keep = in_region(data["position"], region)
            return {k: data[k][keep] for k in names}
        import ctypes

        if self._pre_needed:
            self.cmd("run 0 post no")  # the setup the next run would do: ghosts, counts
            self._pre_needed = False
        n = int(self.lmp.get_natoms())
        ids = self.live_ids()
        subset = None
        if self.removed.any():  # ids have gaps: gather_atoms needs 1..N
            subset = (ctypes.c_int * ids.size)(*ids.tolist())
        out = {}
        for name in names:
            if name == "frozen":
                out[name] = self.frozen[ids - 1].copy()
                continue
            key, typ, cnt = _GATHER[name]
            if subset is None:
                arr = self.lmp.gather_atoms(key, typ, cnt)
            else:
                arr = self.lmp.gather_atoms_subset(key, typ, cnt, n, subset)
            a = np.ctypeslib.as_array(arr).copy()
            out[name] = a.reshape(n, 3) if cnt == 3 else a.reshape(n)
        if "ids" in out:
            out["ids"] = out["ids"].astype(np.int64)
        return out

    def contacts(self) -> dict[str, np.ndarray] | None:
        """The particle-particle contacts now (collective: every rank calls it): ids_a <
        ids_b (LAMMPS ids), the force (N, on a from b: ``pair/local``'s normal force plus
        the granular style's tangential ``p1 p2 p3``), sorted, the same on every rank;
        :mod:`heapflow.io.local_dump` has the convention. None across ranks without
        mpi4py (the ctypes fallback has no gather)."""
        from ..io.local_dump import DEFAULT_ROLES, canonical_contacts

        if self.world.size > 1 and self.world.backend != "mpi4py":
            return None
        if not self._contact_computes:
            self.cmd(["compute hf_pid all property/local patom1 patom2",
                      "compute hf_pf all pair/local fx fy fz p1 p2 p3"])
            self._contact_computes = True
            self._pre_needed = True  # a compute is set up by the next run's setup
        if self._pre_needed:
            self.cmd("run 0 post no")
            self._pre_needed = False
        from lammps import LMP_SIZE_ROWS, LMP_STYLE_LOCAL, LMP_TYPE_ARRAY

        parts = []
        for cid, ncol in (("hf_pid", 2), ("hf_pf", 6)):
            rows = self.lmp.extract_compute(cid, LMP_STYLE_LOCAL, LMP_SIZE_ROWS)
            a = (self.lmp.numpy.extract_compute(cid, LMP_STYLE_LOCAL, LMP_TYPE_ARRAY)
                 if rows else None)  # no pairs on this rank: no array to read
            parts.append(np.zeros((0, ncol)) if a is None
                         else np.array(a, dtype=float).reshape(-1, ncol))
        rows = np.column_stack(parts) if parts[0].shape[0] else np.zeros((0, 8))
        if self.world.size > 1:
            rows = np.concatenate(self.world.allgather(rows))
        c = canonical_contacts(rows, DEFAULT_ROLES[8], 1.0)
        return {"ids_a": c.ids_a, "ids_b": c.ids_b, "force": c.force}

    def add_particles(self, position, radius, velocity=None) -> None:
        """``create_atoms`` and ``set`` commands for the new spheres (their size class
        as the atom type, the setup's density)."""
        position = np.asarray(position, dtype=float).reshape(-1, 3)
        radius = np.asarray(radius, dtype=float).reshape(-1)
        vel = np.zeros_like(position) if velocity is None else np.asarray(velocity, float)
        cls = self.plan.coeffs.classes.classify(2 * radius)
        out = []
        for a in range(radius.size):
            c = int(cls[a]) + 1
            out.append(f"create_atoms {c} single {position[a, 0]:.12g} "
                       f"{position[a, 1]:.12g} {position[a, 2]:.12g} units box")
            out.append(f"set atom {self.next_id + a} diameter {2 * radius[a]:.12g} density "
                       f"{self.density:.10g} vx {vel[a, 0]:.12g} vy {vel[a, 1]:.12g} "
                       f"vz {vel[a, 2]:.12g}")
        out += [f"group c{c} type {c}" for c in sorted({int(k) + 1 for k in cls})]
        if self.plan.skipping:
            out.append("group mobile subtract all frozen")  # adds the new atoms to "mobile"
        self.cmd(out)
        self.next_id += radius.size
        self._pre_needed = True

    def send_flags(self, ids: np.ndarray, flags: np.ndarray) -> None:
        """i_frozen of the atoms ``ids`` (1-based) := ``flags`` (0 mobile, 1 frozen, 2 to
        be removed)."""
        import ctypes

        n = int(ids.size)
        c_ids = (ctypes.c_int * n)(*np.asarray(ids, dtype=np.int64).tolist())
        c_flags = (ctypes.c_int * n)(*np.asarray(flags, dtype=np.int64).tolist())
        self.lmp.scatter_atoms_subset("i_frozen", 0, 1, n, c_ids, c_flags)

    def remove_particles(self, ids) -> None:
        ids = np.asarray(ids, dtype=np.int64)
        # every atom present gets its flag (a new atom may sit in the memory of a deleted
        # one, with a stale i_frozen): 2 for those to remove, 0/1 for the others
        live = self.live_ids()
        flags = self.frozen[live - 1].astype(np.int64)
        flags[np.searchsorted(live, ids)] = 2
        self.send_flags(live, flags)
        self.cmd(["group removed variable removed_flag",
                  "delete_atoms group removed compress no", "group removed clear"])
        self.removed[ids - 1] = True
        self.frozen[ids - 1] = False
        self._pre_needed = True

    def freeze(self, ids, frozen: bool) -> None:
        self.frozen[np.asarray(ids, dtype=np.int64) - 1] = bool(frozen)
        self.apply_frozen()

    def apply_frozen(self) -> None:
        """Send ``frozen`` to LAMMPS (i_frozen of every atom present) and regroup."""
        ids = self.live_ids()
        self.send_flags(ids, self.frozen[ids - 1].astype(np.int64))
        self.cmd(["group frozen clear", "group frozen variable frozen_flag",
                  "group mobile clear", "group mobile subtract all frozen",
                  "velocity frozen set 0.0 0.0 0.0 units box",
                  "set group frozen omega 0.0 0.0 0.0"])
        self._pre_needed = True  # the neighbour lists must drop the frozen-frozen pairs

    def counters(self) -> dict[str, int]:
        ids = self.live_ids()
        # LAMMPS's library interface does not report its neighbour-list builds
        return {"live": int(self.lmp.get_natoms()), "frozen": int(self.frozen[ids - 1].sum()),
                "rebuilds": -1}

    def memory_bytes(self) -> int:
        # LAMMPS reports its memory per rank in its log; the driver's own arrays:
        return int(self.frozen.nbytes + self.removed.nbytes)

    def save(self, checkpoint_dir: Path) -> tuple[dict[str, np.ndarray], dict]:
        """``write_restart`` (every rank; the contact history is in it) and the skipping
        flags; restart files older than the previous checkpoint's are deleted."""
        name = f"lammps-{self.step:012d}.restart"
        ck = Path(checkpoint_dir)
        self.cmd(f"write_restart {ck / name}")
        if self.is_root:  # keep this restart and the previous checkpoint's
            for old in sorted(ck.glob("lammps-*.restart"))[:-2]:
                with contextlib.suppress(FileNotFoundError):
                    old.unlink()
        self._pre_needed = True
        arrays = {"lammps_frozen": self.frozen.astype(np.uint8),
                  "lammps_removed": self.removed.astype(np.uint8)}
        return arrays, {"restart": name, "step": self.step, "next_id": self.next_id,
                        "n_classes": self.plan.n_classes, "ranks": self.world.size}

    def agree_max(self, value: float) -> float:
        return self.world.max(value)

    def close(self) -> None:
        if self.lmp is not None:
            with contextlib.suppress(Exception):
                self.lmp.close()
            self.lmp = None


# --------------------------------------------------------------------------------------
# entry points


def inside_checkpoint_dir(checkpoint_dir, name) -> Path:
    """The restart file a checkpoint's metadata names, which must be a plain file name in
    ``checkpoint_dir`` (a crafted checkpoint could name any path: LAMMPS would read it)."""
    name = str(name)
    path = Path(checkpoint_dir) / name
    if Path(name).name != name or name in ("", ".", "..") or path.is_symlink():
        raise DataFileError(f"{Path(checkpoint_dir)}: the checkpoint names the restart file "
                            f"{name[:80]!r}, which is not a file of this folder; refusing "
                            "to read it")
    return path


def prepare_lammps_rundir(rundir: Path, overwrite: bool) -> None:
    """The heap's run-directory preparation, with the ``lammps/`` folder known."""
    prepare(rundir, overwrite, known=ENTRIES | {"lammps"})


def check_resume_config(cfg, rundir: Path) -> None:
    """Refuse a resume whose config differs from the stored one (a LAMMPS run's feed is
    planned to its end: its duration cannot grow)."""
    from ..config import read_toml
    from ..heap.run import resume_differences

    diffs = resume_differences(read_toml(RunDir(rundir).config), to_toml_dict(cfg))
    if diffs:
        raise ConfigError(f"{rundir / 'config.toml'}: the config differs from the run's at "
                          f"{diffs[0]}; use --overwrite to start over")


def lammps_scene(cfg, rundir: Path, n_classes: int, progress=None,
                 checkpoint_interval: float | None = None):  # fmt: skip
    """The bounded-heap scene of ``cfg`` on LAMMPS: :class:`heapflow.heap.scene.HeapScene`
    with :class:`LammpsEngine` and the replayed feed of the plan."""
    from ..heap.feeding import ReplayFeed
    from ..heap.scene import HeapScene

    plan = build_scene(cfg, n_classes)
    return HeapScene(cfg, rundir, LammpsEngine, ReplayFeed(cfg, plan), progress=progress,
                     engine_options={"plan": plan, "rundir": Path(rundir)},
                     checkpoint_interval=checkpoint_interval, log_prefix="[lammps] ")


def drive(rundir: Path, resume: bool, n_classes: int, progress=None,
          checkpoint_interval: float | None = None) -> None:  # fmt: skip
    """Run (or resume) the scene on this process's ranks; the run directory is prepared.
    ``progress(step, total, natoms, steps_per_second, t)`` is called after each batch."""
    from ..heap.run import resolve_config, run_scene

    cfg = resolve_config(RunDir(rundir).config)
    update = None
    if progress is not None:
        def update(scene):
            progress(scene.step, scene.s_end, scene.engine.counters()["live"],
                     scene.engine.steps_per_second, scene.study_time())

    scene = lammps_scene(cfg, rundir, n_classes, update, checkpoint_interval)
    run_scene(scene, resume and checkpoint_exists(scene.checkpoint_file()))


def run_lammps(config, rundir, np: int = 1, resume: bool = False, overwrite: bool = False,
               progress: bool = True, n_classes: int = DEFAULT_SIZE_CLASSES,
               checkpoint_interval: float | None = None,
               launcher: str | None = None) -> Path:  # fmt: skip
    """Run the bounded heap of ``config`` on LAMMPS into ``rundir`` and return its path.

    ``config``: a HeapRunConfig, a dict or a TOML path; ``np``: MPI ranks (1: in this
    process; more: ``mpirun -np N`` of the same driver); ``resume``/``overwrite`` as for
    ``heapflow simulate``; ``n_classes``: diameter classes (LAMMPS atom types) for the
    per-pair stiffness; ``launcher``: the template that starts the ranks, e.g.
    ``"srun -n {np}"`` (default ``"{mpirun} -np {np}"``; given, it starts them
    even for ``np = 1``). Writes config.toml, run.h5, log.txt, checkpoint/ and lammps/.
    """
    from ..heap.run import resolve_config

    rundir = Path(rundir)
    if np < 1:
        raise ConfigError("--np: must be >= 1")
    cfg = resolve_config(config)
    build_scene(cfg, n_classes)  # every scene error before anything is written
    in_process = np == 1 and launcher is None
    if in_process:
        new_lammps().close()  # module, MPI library, GRANULAR: fail early
    else:
        launcher_command(np, launcher)
    from ..heap.run import check_resume_target, resume_checkpoint_check
    from ..io.lock import RunLock

    check_resume_target(rundir, resume)
    with RunLock(rundir):  # the ranks run under this process's lock
        stored = RunDir(rundir).config
        if resume and stored.is_file():
            check_resume_config(cfg, rundir)
            note = resume_checkpoint_check(RunDir(rundir).checkpoint(LammpsEngine.checkpoint_file))
            if note:
                append_log(rundir, note, prefix="[lammps] ")
        else:
            prepare_lammps_rundir(rundir, overwrite=overwrite)
            write_toml(cfg, stored, header="heapflow simulate --engine lammps: resolved config")
            resume = False
        if in_process:
            with _progress_bar(progress) as bar:
                drive(rundir, resume, n_classes, progress=bar,
                      checkpoint_interval=checkpoint_interval)
        else:
            _run_mpi(rundir, np, resume, n_classes, progress, checkpoint_interval,
                     launcher)
    return rundir


@contextlib.contextmanager
def _progress_bar(enabled: bool):
    """``update(step, total, natoms, sps, t)`` on :func:`heapflow.progress.progress_bar`."""
    if not enabled:
        yield None
        return
    from ..progress import progress_bar

    cols = [("t", "t = {:>9}"), ("sps", "{} steps/s"), ("n", "{} particles")]
    with progress_bar(True, "[bold]lammps", cols) as bar:
        def update(step, total, natoms, sps, t):
            bar(step, total, t=f"{t:.3f} s", sps=f"{sps:,.0f}", n=f"{natoms}")

        yield update


def _run_mpi(rundir: Path, np: int, resume: bool, n_classes: int, progress: bool,
             checkpoint_interval: float | None, launcher: str | None = None) -> None:
    """The driver on ``np`` ranks, started by ``launcher`` (a template, see
    :func:`~heapflow.backends.lammps_env.launcher_command`; default mpirun)."""
    cmd = launcher_command(np, launcher) + [
        sys.executable, "-m", "heapflow.backends.lammps_worker", str(rundir),
        "--size-classes", str(n_classes)]
    if resume:
        cmd.append("--resume")
    if checkpoint_interval is not None:
        cmd += ["--checkpoint-interval", str(checkpoint_interval)]
    env = dict(os.environ)
    env.setdefault("OMP_NUM_THREADS", "1")
    try:
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                text=True, env=env, start_new_session=False)
    except OSError as exc:
        raise LammpsError(f"cannot start the launcher {cmd[0]} ({exc})") from None
    tail: list[str] = []
    error = None

    def pump(bar):
        nonlocal error, tail
        for line in proc.stdout:
            if line.startswith("@@progress "):
                if bar is not None:
                    a = line.split()
                    bar(int(a[1]), int(a[2]), int(a[3]), float(a[4]), float(a[5]))
                continue
            if line.startswith("@@error "):
                error = line[len("@@error "):].strip()
                continue
            if line.startswith("@@interrupted "):
                error = "INTERRUPTED " + line[len("@@interrupted "):].strip()
                continue
            tail.append(line.rstrip())
            tail = tail[-50:]

    with _progress_bar(progress) as bar:
        try:
            pump(bar)
        except KeyboardInterrupt:
            # mpirun forwards SIGINT to the ranks, which checkpoint together and stop
            proc.send_signal(signal.SIGINT)
            pump(None)
        rc = proc.wait()
    if rc != 0 or error:
        from ..heap.scene import RunInterrupted

        if error and error.startswith("INTERRUPTED "):
            raise RunInterrupted(error[len("INTERRUPTED "):])
        msg = error or first_error_line("\n".join(tail)) if (error or tail) else \
            f"{Path(cmd[0]).name} exited with status {rc}"
        raise LammpsError(f"LAMMPS run on {np} ranks failed: {msg}")
