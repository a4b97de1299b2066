"""Running the bounded heap on our engine: configuration, run directory, resume.

:func:`run_heap` resolves and checks the config, prepares the run directory (or checks a
resume against the stored config) and runs :class:`heapflow.heap.scene.HeapScene` on the
numba engine with the live feed; :func:`run_scene` starts or resumes any scene (the LAMMPS
driver uses it too). The scene itself (stages, the per-step order of its operations,
checkpoints) is documented in :mod:`heapflow.heap.scene`.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
from pathlib import Path

from ..config import to_toml_dict, validate, write_toml
from ..errors import ConfigError
from ..fixedmath import tan_degrees
from ..io.atomic import check_free_space
from ..io.checkpoint import checkpoint_exists
from ..io.lock import RunLock
from ..io.rundir import ENTRIES as RUN_ENTRIES
from ..io.rundir import RunDir, prepare
from .config import HeapRunConfig, check_config, load_heap_config
from .feeder import FeedInserter
from .prepare import lattice_fraction
from .scene import HeapScene, RunInterrupted, progress_columns, progress_fields

#: Keys of the resolved config that may differ between a run and its resume (the
#: ballistic feed stream gives the same trajectory on or off: a checkpoint's particles in
#: flight go to the engine at the first feed event when it is turned off).
RESUME_FREE = {("run", "threads"), ("run", "checkpoint_interval"), ("run", "lost"),
               ("feeder", "ballistic"), ("feeder", "handoff_distance")}

__all__ = ["RUNDIR_ENTRIES", "RESUME_FREE", "RunInterrupted", "prepare_rundir",
           "resolve_config", "run_heap"]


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


def config_differences(a, b, prefix=()):
    """The key paths (tuples) at which two nested config dicts differ."""
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            yield from config_differences(a.get(k), b.get(k), (*prefix, k))
    elif a != b:
        yield prefix


def _lookup(d, path):
    for k in path:
        if not isinstance(d, dict) or k not in d:
            return _MISSING
        d = d[k]
    return d


_MISSING = object()


def resume_differences(old: dict, new: dict) -> list[str]:
    """Dotted keys at which a stored config and a new one differ, less those a resume may
    change (:data:`RESUME_FREE`) and less the keys that came into the schema after the
    stored config was written and hold their default in the new one: a new key's default
    is what the code did before the key existed (the rule for every new key), so a run
    made then continues unchanged (``sampling.contacts``, for one)."""
    from .config import HeapRunConfig

    defaults = to_toml_dict(HeapRunConfig())
    out = []
    for k in config_differences(old, new):
        if tuple(k[:2]) in RESUME_FREE:
            continue
        if _lookup(old, k) is _MISSING and _lookup(defaults, k) is not _MISSING \
                and _lookup(new, k) == _lookup(defaults, k):
            continue  # a key newer than the stored config, at its default
        out.append(".".join(k))
    return out


RUNDIR_ENTRIES = RUN_ENTRIES


prepare_rundir = prepare  # the run directory's own module holds it


@contextlib.contextmanager
def scene_progress(enabled: bool, label: str = "[bold]heap"):
    """A progress bar for a scene (:func:`heapflow.progress.progress_bar`): yields
    ``update(scene)``, or None when disabled."""
    if not enabled:
        yield None
        return
    from ..progress import progress_bar

    with progress_bar(True, label, progress_columns()) as bar:
        def update(scene):
            bar(scene.step, scene.s_end, **progress_fields(scene))

        yield update


def run_scene(scene: HeapScene, resume: bool, longer: bool = False) -> None:
    """Start or resume ``scene`` in its (prepared) run directory and run it to the end."""
    try:
        if resume and checkpoint_exists(scene.checkpoint_file()):
            scene.restore()
            if longer:
                if scene.root:
                    write_toml(scene.cfg, RunDir(scene.rundir).config,
                               header="heapflow simulate: resolved configuration (SI units)")
                    scene.store.set_attrs(config=json.dumps(to_toml_dict(scene.cfg)))
                if scene.complete:
                    scene.extend()
            if scene.complete:
                scene.log("resume: the run is already complete")
                return
        else:
            scene.start_new()
            scene.checkpoint()
        scene.run()
    finally:
        scene.close()


def _resume_check(cfg: HeapRunConfig, stored: Path) -> bool:
    """Refuse a resume whose config differs from the stored one (only a longer
    run.duration may differ: it continues the same experiment in the same box). Returns
    whether the run is being made longer."""
    from ..config import read_toml

    old = read_toml(stored)
    new = to_toml_dict(cfg)
    diffs = resume_differences(old, new)
    longer = False
    if "run.duration" in diffs and set(diffs) <= {"run.duration", "geometry.height"}:
        longer = float(new["run"]["duration"]) > float(old["run"]["duration"])
        if not longer:
            raise ConfigError(f"{stored}: run.duration = {float(new['run']['duration']):g} s "
                              f"is shorter than the run's {float(old['run']['duration']):g} "
                              "s; a resume can only make a run longer (use --overwrite to "
                              "start over)")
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
    return longer


def run_heap(config, rundir, progress: bool = True, resume: bool = False,
             overwrite: bool = False, threads: int | None = None,
             engine: str = "numba") -> Path:
    """Run the bounded-heap DEM on our engine (``engine``: ``"numba"``, the CPU, or
    ``"cuda"``, a GPU through numba-cuda) into ``rundir`` and return its path.

    ``config``: a :class:`HeapRunConfig`, a dict (as from TOML) or a TOML path. ``rundir``
    gets ``config.toml`` (resolved), ``run.h5``, ``log.txt`` and ``checkpoint/``. An
    existing non-empty ``rundir`` is refused unless ``resume`` (continue from its
    checkpoint; the config must match the stored one, except a longer ``run.duration``)
    or ``overwrite`` (start over). ``threads`` overrides ``run.threads``. Raises
    :class:`HeapflowError` subclasses with a one-line message on bad input (before
    anything is written).
    """
    import numpy as np

    from ..engines.registry import engine_class
    from .feeding import LiveFeed

    engine_type = engine_class(engine)

    rundir = Path(rundir)
    cfg = resolve_config(config)
    if threads is not None:
        if threads < 1:
            raise ConfigError("--threads: must be >= 1")
        cfg.run.threads = int(threads)
    if not rundir.exists():
        check_resume_target(rundir, resume)  # before the lock would make the folder
    with RunLock(rundir) as lock:
        # under the lock: a run that holds the folder (and may not have written its
        # config yet) is named as its holder, not as "nothing to resume"
        check_resume_target(rundir, resume)
        stored = RunDir(rundir).config
        longer = False
        note = None
        if resume and stored.is_file():
            longer = _resume_check(cfg, stored)
            note = resume_checkpoint_check(RunDir(rundir).checkpoint(engine_type.checkpoint_file))
        else:
            prepare_rundir(rundir, overwrite=overwrite)
            resume = False
        if not resume:
            check_memory(cfg)
            check_free_space(rundir, estimated_run_bytes(cfg), "the run", started=False)
            write_toml(cfg, stored,
                       header="heapflow simulate: resolved configuration (SI units)")
        with scene_progress(progress) as bar:
            rng = np.random.Generator(np.random.PCG64(cfg.run.seed))
            scene = HeapScene(cfg, rundir, engine_type,
                              LiveFeed(cfg, rng, cfg.box_height(cfg.schedule())), progress=bar)
            if lock.note:
                scene.log(lock.note)
            if note:
                scene.log(note)
            if not resume:
                scene.log(f"new run: W = {cfg.geometry.width} m, T = {cfg.geometry.gap} m, "
                          f"dt = {cfg.dt:g} s, seed {cfg.run.seed}, engine {engine_type.name}")
            run_scene(scene, resume, longer)
    return rundir


def resume_checkpoint_check(path: Path) -> str | None:
    """Before a resume: refuse one with neither ``path`` nor its previous checkpoint (a
    resume never deletes: only ``--overwrite`` starts over), and remove what killed
    checkpoint writes left behind. Returns a line for the log, or None."""
    from ..io.checkpoint import previous_path, remove_stale_temporaries

    if not checkpoint_exists(path):
        raise ConfigError(f"{path.parent}: no checkpoint to resume from ({path.name} and "
                          f"{previous_path(path).name} are missing: the run stopped before "
                          "its first one, or they were removed); nothing was changed; "
                          "use --overwrite to start over")
    gone = remove_stale_temporaries(path.parent)
    if gone:
        return (f"resume: removed {len(gone)} temporary file(s) of interrupted checkpoint "
                f"writes ({', '.join(gone)})")
    return None


def check_resume_target(rundir: Path, resume: bool) -> None:
    """``--resume`` needs an existing run directory: a one-line error otherwise."""
    if resume and not RunDir(rundir).config.is_file():
        what = "does not exist" if not rundir.exists() else "holds no run (no config.toml)"
        raise ConfigError(f"{rundir}: {what}; nothing to resume (leave out --resume to "
                          "start a new run)")


#: Memory of a heap run: the interpreter with numpy, numba and the compiled kernels (the
#: tiny heap of tests/test_scene_pin.py peaks at 310 MB RSS) plus, per particle present,
#: the engine's arrays, lists and the scene's copies (the paper case: 216 807 particles
#: built, peaked at 817 MB RSS, 2.3 kB a particle, 2026-12-23; 193 035 built, 797 MB RSS
#: 0.2 s into q1, 2.5 kB a particle, 2026-12-24; 2.6 kB taken).
MEMORY_BASE_BYTES = 310e6
MEMORY_PER_PARTICLE_BYTES = 2600.0


def particle_budget(cfg: HeapRunConfig) -> dict:
    """Particle counts of a run's plan (estimates, floats): ``per_area`` (particles per m^2
    of the x-z section at phi_bar), ``heap_area`` (m^2 of the prepared heap: the base
    layer and the plane at alpha_1), ``built`` (the packed heap; 0 for a fill), ``base``
    (the base layer a fill lays first; 0 for a packed heap) and ``fed`` (what the feed
    schedule adds from the preparation to the end)."""
    g, p, d = cfg.geometry, cfg.preparation, cfg.particles
    vp = math.pi / 6 * d.diameter * d.diameter * d.diameter * (1 + d.polydispersity ** 2)
    per_area = g.gap * cfg.feeder.phi_bar / vp
    area = g.width * p.base_height + 0.5 * g.width * g.width * tan_degrees(p.angle)
    packed = p.method == "packed"
    # a lattice filled to the plane holds c = phi_lattice / phi_bar of a random packing
    # (compaction "random" fills it higher by 1 / c, as many particles as phi_bar gives)
    fill = 1.0
    if packed and p.compaction == "none":
        fill = min(1.0, lattice_fraction(g.gap, d.diameter, d.polydispersity)
                   / cfg.feeder.phi_bar)
    return {"per_area": per_area, "heap_area": area,
            "built": per_area * area * fill if packed else 0.0,
            "base": 0.0 if packed else per_area * g.width * p.base_height,
            "fed": per_area * cfg.schedule().volume(-p.duration, cfg.run.duration)}


def estimated_particles(cfg: HeapRunConfig) -> tuple[int, int]:
    """(built, at the end) particle counts of a run (:func:`particle_budget`)."""
    b = particle_budget(cfg)
    return round(b["built"]), round(b["built"] + b["base"] + b["fed"])


def available_memory() -> float | None:
    """MemAvailable of /proc/meminfo (bytes), or None where there is none."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024.0
    except OSError:
        return None
    return None


def check_memory(cfg: HeapRunConfig, available: float | None = None) -> None:
    """Refuse, before anything is built, a run whose particles would not fit in 80 % of
    the machine's available memory (one line with both figures)."""
    built, end = estimated_particles(cfg)
    need = MEMORY_BASE_BYTES + MEMORY_PER_PARTICLE_BYTES * max(built, end)
    have = available_memory() if available is None else available
    if have is not None and need > 0.8 * have:
        raise ConfigError(f"the run needs about {need / 1e9:.3g} GB of memory (~{built} "
                          f"particles built, ~{end} at the end, {MEMORY_PER_PARTICLE_BYTES:.0f}"
                          f" bytes each), more than 80 % of the {have / 1e9:.3g} GB this "
                          "machine has available: make the heap smaller (geometry.width, "
                          "preparation.base_height) or run it on a larger machine")


def estimated_run_bytes(cfg: HeapRunConfig) -> int:
    """A rough size of a run directory (m^3 of heap at most the box's fill, ~120 bytes
    per particle and snapshot, two checkpoints of ~400 bytes per particle), for the free
    space check before a run starts."""
    import math

    g, p = cfg.geometry, cfg.particles
    d = p.diameter
    n = g.width * cfg.box_height(cfg.schedule()) * g.gap * 0.6 / (math.pi / 6 * d * d * d)
    s = cfg.sampling
    n_snap = 1 + (cfg.preparation.duration + cfg.run.duration) / s.snapshot_interval \
        if s.snapshot_interval else 2
    return int(n * (120 * n_snap + 800)) + (8 << 20)


# --------------------------------------------------------------------------------------
# branching: continue a run's checkpoint at the feed change with another feed schedule

#: Keys of the resolved config a branch may set differently from its source run: the
#: feed after the change and the run's length (the schedules must agree before t = 0).
BRANCH_FREE = {("feed",), ("run", "duration")}

#: Root attributes of run.h5 that a run's end writes; a branch removes them until its own
#: end writes them again.
END_ATTRS = ("finished", "n_removed", "n_lost", "max_speed", "max_overlap",
             "inserted_volume", "inserted_count", "failed_insertions")

#: Where a run directory keeps a copy of its checkpoint at the feed change.
CHANGE_CHECKPOINT = "change.h5"


def change_checkpoint(rundir: Path) -> tuple[Path, dict]:
    """The checkpoint of ``rundir`` written at the feed change (t = 0, before any step of
    the main stage): ``checkpoint/change.h5``, or ``state.h5`` / ``state.prev.h5`` where
    that is the one (a run of one step after the change keeps it as its previous
    checkpoint). Returns (path, meta); a one-line error when there is none."""
    from ..io.checkpoint import CHECKPOINT_NAME, previous_path, read_checkpoint

    ck = RunDir(rundir).checkpoints
    for path in (ck / CHANGE_CHECKPOINT, ck / CHECKPOINT_NAME,
                 previous_path(ck / CHECKPOINT_NAME)):
        if not path.is_file():
            continue
        _, _, meta = read_checkpoint(path)
        if (meta.get("stage") == "main" and not meta.get("complete")
                and meta.get("s_zero") is not None and int(meta["step"]) == int(meta["s_zero"])):
            return path, meta
    raise ConfigError(f"{rundir}: holds no checkpoint at the feed change (t = 0) to branch "
                      "from; prepare it with a run that ends one step after the change")


def keep_change_checkpoint(rundir: Path) -> Path:
    """Copy the checkpoint at the feed change to ``checkpoint/change.h5`` (atomically), so
    that it outlives the run's later checkpoints. Returns its path."""
    from ..io.atomic import atomic_path

    path, _ = change_checkpoint(rundir)
    dest = RunDir(rundir).checkpoint(CHANGE_CHECKPOINT)
    if path != dest:
        with atomic_path(dest, suffix=".h5.tmp") as tmp:
            shutil.copyfile(path, tmp)
    return dest


def _branch_config(config, source: Path) -> HeapRunConfig:
    """The branch's resolved config: ``config`` with the source's box height and insertion
    interval where it sets none (they are part of the state at the change)."""
    from ..config import read_toml

    src = read_toml(RunDir(source).config)
    if isinstance(config, str | os.PathLike):
        cfg = load_heap_config(Path(config))
    elif isinstance(config, dict):
        cfg = validate(HeapRunConfig, config)
    else:
        cfg = config.model_copy(deep=True)
    if cfg.geometry.height is None:
        cfg.geometry.height = float(src["geometry"]["height"])
    if cfg.feeder.interval_steps is None:
        cfg.feeder.interval_steps = int(src["feeder"]["interval_steps"])
    return resolve_config(cfg)


def branch_differences(source_cfg: dict, cfg: HeapRunConfig) -> list[str]:
    """Why a branch config cannot continue a source run's state at the change: the keys
    (dotted) at which the two differ outside the feed, run.duration and the keys a resume
    may change, and ``feed`` when the two schedules differ before t = 0."""
    import numpy as np

    new = to_toml_dict(cfg)
    diffs = [d for d in resume_differences(source_cfg, new)  # new keys at default: same
             if tuple(d.split(".")[:1]) not in BRANCH_FREE
             and tuple(d.split(".")[:2]) not in BRANCH_FREE]
    old_sched = validate(HeapRunConfig, source_cfg).schedule()
    sched = cfg.schedule()
    t = np.linspace(-cfg.preparation.duration, 0.0, 257)
    before = [ct for ct in (*old_sched.change_times(), *sched.change_times()) if ct < 0]
    if before or not np.array_equal(old_sched.rate(t), sched.rate(t)) or not np.array_equal(
            old_sched.volume(t[0], t), sched.volume(t[0], t)):
        diffs.append("feed (the schedules differ before t = 0)")
    return diffs


def branch_run(source, config, rundir, progress: bool = True, resume: bool = False,
               overwrite: bool = False, threads: int | None = None) -> Path:
    """Continue the run directory ``source`` from its checkpoint at the feed change
    (:func:`change_checkpoint`) with the feed schedule and ``run.duration`` of ``config``
    (a path, a dict or a HeapRunConfig; every other key must equal the source's, and the
    two schedules must agree before t = 0) into the new run directory ``rundir``: its
    config.toml, run.h5 (the source's rows up to the change), log.txt and checkpoint,
    then the run to its end as :func:`run_heap` would continue it. The new run.h5 records
    the source (attribute ``branched_from``: path, checkpoint digest and step). The
    result is an ordinary run directory, bit for bit the run that ``config`` would give
    from the start (tested). ``resume`` continues an interrupted branch."""
    import json as _json

    from ..io.lock import RunLock as _Lock

    source, rundir = Path(source), Path(rundir)
    if not RunDir(source).config.is_file() or not RunDir(source).run_file.is_file():
        raise ConfigError(f"{source}: not a run directory (no config.toml and run.h5) to "
                          "branch from")
    if resume and overwrite:
        raise ConfigError("--resume and --overwrite exclude each other")
    cfg = _branch_config(config, source)
    if threads is not None:
        cfg.run.threads = int(threads)
    if resume and RunDir(rundir).config.is_file():
        return run_heap(cfg, rundir, progress=progress, resume=True, threads=threads)
    from ..config import read_toml

    diffs = branch_differences(read_toml(RunDir(source).config), cfg)
    if diffs:
        raise ConfigError(f"{source}: the branch config differs from the run's at "
                          f"{diffs[0]}; a branch may change only the feed after t = 0 and "
                          "run.duration")
    # a reader's lock on the source: sibling branches copy it at once, no run writes it
    with _Lock(source, shared=True), _Lock(rundir):
        path, meta = change_checkpoint(source)
        prepare_rundir(rundir, overwrite=overwrite or resume)
        record = _copy_branch(source, path, meta, cfg, rundir)
    from ..io.runlog import append_log

    append_log(rundir, "branched from " + _json.dumps(record))
    return run_heap(cfg, rundir, progress=progress, resume=True, threads=threads)


def _copy_branch(source: Path, ckpt: Path, meta: dict, cfg: HeapRunConfig,
                 rundir: Path) -> dict:
    """Copy the source's run.h5, log and checkpoint at the change into ``rundir``, set the
    branch's run.h5 attributes, write its config.toml last (a branch set up half-way has
    none, and is set up again). Returns the ``branched_from`` record."""
    import h5py

    from ..engines.numba import NumbaEngine
    from ..io.atomic import atomic_path
    from ..io.store import RunStoreWriter
    from .feeding import LiveFeed

    RunDir(rundir).checkpoints.mkdir(parents=True, exist_ok=True)
    for src, dest in ((RunDir(source).run_file, RunDir(rundir).run_file),
                      (ckpt, RunDir(rundir).checkpoint(NumbaEngine.checkpoint_file))):
        with atomic_path(dest, suffix=".tmp") as tmp:
            shutil.copyfile(src, tmp)
    if RunDir(source).log.is_file():
        shutil.copyfile(RunDir(source).log, RunDir(rundir).log)
    with h5py.File(ckpt, "r") as f:
        digest = f.attrs.get("sha256")
    record = {"source": str(source.resolve()), "checkpoint": ckpt.name,
              "checkpoint_sha256": digest.decode() if isinstance(digest, bytes) else
              str(digest), "step": int(meta["step"]), "t": 0.0}
    import numpy as np

    scene = HeapScene(cfg, rundir, NumbaEngine,
                      LiveFeed(cfg, np.random.Generator(np.random.PCG64(cfg.run.seed)),
                               cfg.box_height(cfg.schedule())))
    attrs = scene.store_attrs()
    prov = json.loads(attrs["provenance"])
    prov["branched_from"] = record
    attrs.update(provenance=json.dumps(prov, default=str, separators=(",", ":")),
                 branched_from=json.dumps(record))
    with h5py.File(RunDir(rundir).run_file, "a") as f:
        for k in [k for k in f.attrs if k in END_ATTRS or k.startswith("ballistic_")]:
            del f.attrs[k]
    RunStoreWriter(RunDir(rundir).run_file).set_attrs(**attrs)
    write_toml(cfg, RunDir(rundir).config,
               header="heapflow simulate: resolved configuration (SI units); a branch")
    return record
