"""Running a study's runs through Dask: one code path for this machine
(``LocalCluster``), a running scheduler (``--address``) and SLURM or PBS (dask-jobqueue).

Each run is a subprocess of the ``heapflow`` CLI started by a worker (``heapflow
simulate`` for a preparation, ``heapflow branch`` for a branch), not a call inside the
worker: a run holds its run directory's lock, its signal handlers and its engine threads
in its own process, so a worker killed with ``kill -9`` leaves an ordinary run directory
whose last checkpoint a re-run resumes (the run gets SIGTERM when its worker dies, and
writes a checkpoint first), and a worker's memory never holds a finished run's heap.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ..config import read_toml
from ..errors import ConfigError, HeapflowError
from ..io.atomic import atomic_write_text
from ..io.rundir import RunDir
from .plan import PlannedRun, StudyPlan, clock
from .state import STATE_NAME, StudyState, file_digest, json_digest

#: The Dask event topic of the runs' start lines.
TOPIC = "heapflow-study"


class StudyFailed(HeapflowError):
    """A run of the study failed (exit status 1); the others went on."""

    exit_status = 1


def run_spec(run: PlannedRun, outdir: Path) -> dict:
    """What a worker needs to run ``run``: its kind, config file, run directory and the
    run directory it branches from (absolute paths)."""
    out = outdir.resolve()
    return {"name": run.name, "kind": run.kind, "config": str(out / "configs" / f"{run.name}.toml"),
            "rundir": str(out / "runs" / run.name),
            "source": str(out / "runs" / run.after) if run.after else None,
            "threads": int(run.config["run"]["threads"]),
            "log": str(out / "logs" / f"{run.name}.txt")}


def _die_with_parent() -> None:  # pragma: no cover - runs in the child
    """In the run's process before exec: SIGTERM when the worker that started it dies
    (Linux prctl PR_SET_PDEATHSIG); the run then checkpoints and stops."""
    import ctypes

    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)


def wait_for_lock(rundir: Path, timeout: float = 300.0) -> None:
    """Wait until no process holds ``rundir``'s lock (a run whose worker was killed may
    still be writing its checkpoint); a one-line error after ``timeout`` seconds."""
    from ..io.lock import RunLock

    if not rundir.is_dir():
        return
    t0 = time.monotonic()
    while True:
        try:
            with RunLock(rundir):
                return
        except ConfigError:
            if time.monotonic() - t0 > timeout:
                raise
            time.sleep(1.0)


def run_command(spec: dict) -> list[str]:
    """The command line of a run: resume when its directory holds a checkpoint."""
    from ..io.checkpoint import checkpoint_exists, checkpoint_path

    rundir = Path(spec["rundir"])
    resume = RunDir(rundir).config.is_file() and checkpoint_exists(checkpoint_path(rundir))
    cmd = [sys.executable, "-m", "heapflow.cli"]
    if spec["kind"] == "prepare":
        cmd += ["simulate", spec["config"]]
    else:
        cmd += ["branch", spec["source"], spec["config"]]
    cmd += ["-o", str(rundir), "--threads", str(spec["threads"]), "--quiet"]
    if resume:
        cmd.append("--resume")
    elif rundir.exists():
        cmd.append("--overwrite")
    return cmd


#: How often a branch is started again when its source was held by a sibling branch.
SOURCE_BUSY_TRIES = 20


def _launch(spec: dict, cmd: list[str]) -> tuple[int, float]:
    """Run ``cmd`` with its output appended to the run's log; (exit status, CPU s)."""
    Path(spec["log"]).parent.mkdir(parents=True, exist_ok=True)
    with open(spec["log"], "ab") as log:
        log.write(("$ " + " ".join(cmd) + "\n").encode())
        log.flush()
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT,
                                preexec_fn=_die_with_parent)
        try:
            _, status, usage = os.wait4(proc.pid, 0)
            proc.returncode = rc = os.waitstatus_to_exitcode(status)
        except BaseException:
            proc.send_signal(signal.SIGTERM)
            proc.wait()
            raise
    return rc, usage.ru_utime + usage.ru_stime


def _log_tail(spec: dict) -> str:
    lines = Path(spec["log"]).read_text(errors="replace").strip().splitlines()
    return lines[-1] if lines else ""


def execute_run(spec: dict, *after) -> dict:
    """Run one planned run to its end (on a worker, or here): the ``heapflow`` subprocess,
    its output appended to the study's log of the run; a preparation keeps its checkpoint
    at the change. Sibling branches copy their source at once (a reader's lock,
    :class:`heapflow.io.lock.RunLock` ``shared``); a branch whose source a writer holds at
    that moment (the preparation itself, resumed by another process) waits for the lock
    and is started again. Returns {name, rc, wall_s,
    cpu_s (the run's CPU time), host, run_digest, job (the batch job it ran in:
    :func:`batch_job`)}; raises :class:`StudyFailed` when the run fails."""
    import random
    import socket

    rundir = Path(spec["rundir"])
    t0 = time.monotonic()
    cpu = 0.0
    for attempt in range(SOURCE_BUSY_TRIES):
        if spec["source"]:
            wait_for_lock(Path(spec["source"]))
        wait_for_lock(rundir)
        cmd = run_command(spec)
        _event({"name": spec["name"], "event": "start", "host": socket.gethostname(),
                "resume": "--resume" in cmd})
        rc, used = _launch(spec, cmd)
        cpu += used
        busy = spec["source"] and f"{spec['source']}: in use by another heapflow run" \
            in _log_tail(spec)
        if rc != 2 or not busy or attempt == SOURCE_BUSY_TRIES - 1:
            break
        time.sleep(random.uniform(0.5, 2.0))
    wall = time.monotonic() - t0
    if rc != 0:
        raise StudyFailed(f"{spec['name']}: exit status {rc} ({_log_tail(spec)})")
    if spec["kind"] == "prepare":
        from ..heap.run import keep_change_checkpoint

        keep_change_checkpoint(rundir)
    return {"name": spec["name"], "rc": rc, "wall_s": wall, "host": socket.gethostname(),
            "cpu_s": cpu, "job": batch_job(),
            "run_digest": file_digest(RunDir(rundir).run_file)}


def batch_job() -> str | None:
    """The SLURM (or PBS) job this process runs in (its id; an array task's
    ARRAYID_TASK), or None outside a batch job."""
    env = os.environ
    if env.get("SLURM_ARRAY_JOB_ID") and env.get("SLURM_ARRAY_TASK_ID"):
        return f"slurm:{env['SLURM_ARRAY_JOB_ID']}_{env['SLURM_ARRAY_TASK_ID']}"
    if env.get("SLURM_JOB_ID"):
        return f"slurm:{env['SLURM_JOB_ID']}"
    if env.get("PBS_JOBID"):
        return f"pbs:{env['PBS_JOBID']}"
    return None


def _event(msg: dict) -> None:
    """Send a start line to the study's client (nothing outside a Dask worker)."""
    try:
        from distributed import get_worker

        get_worker().log_event(TOPIC, msg)
    except (ImportError, ValueError):
        pass


# --- what is finished, what changed ---------------------------------------------------


def finished(run: PlannedRun, outdir: Path, state: StudyState) -> bool:
    """Whether ``run`` finished with this config: its run.h5 says complete, its
    config.toml is the planned one, a preparation keeps its checkpoint at the change, and
    run.h5's digest is the one recorded when it finished (recorded now if the run was
    made outside this state, e.g. by an sbatch job array)."""
    import h5py

    from ..heap.run import CHANGE_CHECKPOINT

    rd = outdir / "runs" / run.name
    rec = state.runs.get(run.name, {})
    if not RunDir(rd).run_file.is_file() or not RunDir(rd).config.is_file():
        return False
    try:
        with h5py.File(RunDir(rd).run_file, "r") as f:
            complete = int(f.attrs.get("complete", 0)) == 1
    except OSError:
        return False
    if not complete:
        return False
    if run.kind == "prepare" and not RunDir(rd).checkpoint(CHANGE_CHECKPOINT).is_file():
        return False
    digest = file_digest(RunDir(rd).run_file)
    if rec.get("status") == "done" and rec.get("run_digest") not in (None, digest):
        raise ConfigError(f"{rd / 'run.h5'}: changed since the study finished the run (its "
                          "SHA-256 differs from study.json's); remove the folder to run it "
                          "again")
    state.runs[run.name] = dict(rec, kind=run.kind, status="done", run_digest=digest,
                                config_digest=json_digest(run.config))
    return True


def check_changes(plan: StudyPlan, outdir: Path) -> None:
    """Refuse a plan that would change a run the study has made (finished or started):
    one line naming the run and the first differing key of its config."""
    from ..heap.run import resume_differences

    for run in plan.runs:
        stored = RunDir(outdir / "runs" / run.name).config
        if not stored.is_file():
            continue
        diffs = resume_differences(read_toml(stored), run.config)
        if diffs:
            raise ConfigError(
                f"{plan.study.source}: would change the run {run.name} that this study "
                f"made in {outdir / 'runs'} at {diffs[0]} (set by STUDY.toml's "
                f"{_study_key(diffs[0])}); use another -o, or remove that run's folder")


def _study_key(key: str) -> str:
    """The STUDY.toml key that sets a heap config key."""
    if key.startswith("feed"):
        return "study.rates / study.ramp"
    if key == "run.duration":
        return "study.duration / study.steady_duration"
    if key in ("geometry.height", "feeder.interval_steps"):
        return "study.rates (the shared box and insertion interval)"
    if key == "run.seed":
        return "study.seeds"
    return f"the base config's {key}"


# --- the cluster ------------------------------------------------------------------------


@contextlib.contextmanager
def dask_client(scheduler: str, workers: int, threads: int, address: str | None = None,
                resources=None, log_directory: Path | None = None):
    """A ``distributed.Client`` for ``scheduler``: ``local`` (a LocalCluster of
    ``workers`` single-threaded worker processes, each running one run of ``threads``
    engine threads at a time), ``dask`` (the scheduler at ``address``), ``slurm`` or
    ``pbs`` (dask-jobqueue: ``workers`` jobs of one worker each, with ``threads`` cores,
    the memory, wall time, partition/queue, account and extra directives of
    [resources]; the jobs' output files in ``log_directory``, else the current folder)."""
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise ModuleNotFoundError("this needs Dask: pip install \"heapflow[study]\"",
                                  name="distributed") from None
    cluster = None
    if scheduler == "local":
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=40)
    elif scheduler == "dask":
        if not address:
            raise ConfigError("--address: the scheduler's address (tcp://host:8786) is "
                              "required with --scheduler dask")
    elif scheduler in ("slurm", "pbs"):
        try:
            import dask_jobqueue
        except ImportError:
            raise ModuleNotFoundError("this needs dask-jobqueue", name="dask_jobqueue") \
                from None
        kind = dask_jobqueue.SLURMCluster if scheduler == "slurm" else dask_jobqueue.PBSCluster
        r = resources
        opts = {"cores": threads, "processes": 1, "memory": r.memory, "walltime": r.walltime,
                "job_extra_directives": list(r.job_extra), "python": sys.executable}
        if r.partition:
            opts["queue"] = r.partition
        if r.account:
            opts["account"] = r.account
        if log_directory is not None:
            opts["log_directory"] = str(log_directory)
        cluster = kind(**opts)
        cluster.scale(jobs=workers)
    else:
        raise ConfigError(f"--scheduler: {scheduler!r} is not local, dask, slurm or pbs")
    client = Client(cluster if cluster is not None else address)
    try:
        yield client
    finally:
        with contextlib.suppress(Exception):
            client.close()
        if cluster is not None:
            with contextlib.suppress(Exception):
                cluster.close()


def default_workers(threads: int) -> int:
    """Runs at once on this machine: its cores over a run's threads (at least 1)."""
    return max(1, (os.cpu_count() or 1) // max(threads, 1))


def _bar(done: int, total: int, t0: float, work_done: float, work_total: float) -> str:
    frac = work_done / work_total if work_total > 0 else done / max(total, 1)
    n = 20
    fill = int(round(n * frac))
    el = time.monotonic() - t0
    left = el * (1 - frac) / frac if frac > 0 else float("nan")
    return (f"[{'#' * fill}{'.' * (n - fill)}] {done}/{total} runs, "
            f"{clock(el)} so far" + (f", about {clock(left)} left" if frac > 0 and
                                    done < total else ""))


def run_runs(plan: StudyPlan, outdir: Path, state: StudyState, todo: list[PlannedRun],
             client, echo: Callable[[str], Any]) -> list[str]:
    """Submit ``todo`` (dependencies as futures) and follow them: a line per run as it
    starts and ends, the study bar, the state saved after every run. Returns the names
    of the runs that failed."""
    from distributed import as_completed

    pending = {r.name for r in todo}
    futures, by_key = {}, {}
    t0 = time.monotonic()
    client.subscribe_topic(TOPIC, lambda ev: echo(
        f"start {ev[1]['name']} on {ev[1]['host']}"
        + (" (resuming its checkpoint)" if ev[1].get("resume") else "")))
    for r in todo:
        spec = run_spec(r, outdir)
        deps = [futures[r.after]] if r.after in pending else []
        state.runs[r.name] = dict(state.runs.get(r.name, {}), kind=r.kind, status="started",
                                  config_digest=json_digest(r.config))
        fut = client.submit(execute_run, spec, *deps, pure=False,
                            key=f"heapflow-study-{r.name}-{time.time_ns()}")
        futures[r.name] = fut
        by_key[fut.key] = r
    state.save()
    failed = []
    total_work = sum(r.particle_steps for r in todo)
    done_work = 0.0
    done = 0
    for fut in as_completed(list(futures.values())):
        r = by_key[fut.key]
        done += 1
        try:
            res = fut.result()
        except Exception as exc:  # a failed run: the others go on
            failed.append(r.name)
            echo(f"FAILED {r.name}: {str(exc).splitlines()[0] if str(exc) else exc!r}")
            continue
        done_work += r.particle_steps
        state.runs[r.name].update(status="done", run_digest=res["run_digest"],
                                  wall_s=res["wall_s"], cpu_s=res["cpu_s"],
                                  host=res["host"], job=res.get("job"))
        state.save()
        echo(f"done  {r.name} in {res['wall_s']:.1f} s")
        echo(_bar(done, len(todo), t0, done_work, total_work))
    return failed


def write_configs(plan: StudyPlan, outdir: Path) -> None:
    """``DIR/configs/NAME.toml`` of every run (atomically; unchanged files are kept)."""
    import tomli_w

    for r in plan.runs:
        path = outdir / "configs" / f"{r.name}.toml"
        text = (f"# heapflow study: the resolved config of {r.name} ({r.kind})\n"
                + tomli_w.dumps(r.config))
        if not path.is_file() or path.read_text() != text:
            atomic_write_text(path, text)
    atomic_write_text(outdir / "plan.json", json.dumps(
        {"runs": [dict(run_spec(r, outdir), after=r.after) for r in plan.runs]},
        indent=1) + "\n")


def check_study_folder(outdir: Path) -> None:
    """Refuse a study folder that is a file, or holds something but no study."""
    from ..io.lock import LOCK_NAME

    if outdir.exists() and not outdir.is_dir():
        raise ConfigError(f"{outdir}: exists and is not a folder")
    if outdir.is_dir() and any(e.name != LOCK_NAME for e in outdir.iterdir()) \
            and not (outdir / STATE_NAME).is_file():
        raise ConfigError(f"{outdir}: exists and holds no study (no {STATE_NAME}); give a "
                          "new or empty folder")


def open_state(plan: StudyPlan, outdir: Path) -> StudyState:
    """Under the study's lock: the state (new or loaded), the plan checked against the
    runs made (:func:`check_changes`), the study recorded, every run's config and
    plan.json written."""
    state = StudyState.load(outdir / STATE_NAME)
    check_changes(plan, outdir)
    study = plan.study
    state.study = {"source": str(study.source), "digest": json_digest(
        study.model_dump(mode="json", exclude={"source"}))}
    write_configs(plan, outdir)
    return state


def run_study(study, outdir, scheduler: str = "local", workers: int | None = None,
              address: str | None = None, echo: Callable[[str], Any] = print,
              analysis: bool = True) -> dict:
    """Run the study (``study``: a :class:`StudyConfig` or a STUDY.toml path) into
    ``outdir``: its runs under ``outdir/runs/`` (finished ones skipped, interrupted ones
    resumed), then the pooled analysis (:func:`heapflow.study.analysis.analyze_study`,
    redone only where its inputs changed). Holds ``outdir``'s lock throughout (a second
    study on it is refused). Returns the analysis result."""
    from ..io.lock import RunLock
    from .config import StudyConfig, load_study
    from .plan import plan_study

    if not isinstance(study, StudyConfig):
        study = load_study(study)
    plan = plan_study(study)
    outdir = Path(outdir)
    check_study_folder(outdir)
    with RunLock(outdir, what="study"):
        state = open_state(plan, outdir)
        todo = [r for r in plan.runs if not finished(r, outdir, state)]
        state.save()
        echo(f"study: {len(plan.runs)} runs, {len(plan.runs) - len(todo)} finished "
             f"already, {len(todo)} to run")
        failed = []
        if todo:
            threads = study.resources.threads
            n = workers or default_workers(threads)
            with dask_client(scheduler, n, threads, address, study.resources,
                             log_directory=(outdir / "logs" / scheduler).resolve()) as client:
                if scheduler == "dask":  # the running scheduler's workers, not --workers
                    n = len(client.scheduler_info().get("workers", {}))
                echo(f"scheduler: {scheduler} ({client.scheduler.address}), "
                     f"{n} worker(s) x {threads} thread(s)"
                     + (f", jobs' output in {outdir / 'logs' / scheduler}"
                        if scheduler in ("slurm", "pbs") else ""))
                failed = run_runs(plan, outdir, state, todo, client, echo)
        if failed:
            raise StudyFailed(f"{len(failed)} run(s) failed ({', '.join(failed[:3])}); "
                              f"their logs are in {outdir / 'logs'}; run the study again "
                              "to resume them")
        if not analysis:
            return {}
        from .analysis import analyze_study

        return analyze_study(plan, outdir, state, echo=echo)
