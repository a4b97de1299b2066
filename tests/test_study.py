"""heapflow study (issue 27): the schema, the planner and its saving, the branch operation
(bit for bit the run its config gives from the start), the refusals (a changed key of a
made run, a second study on the folder), and, in the slow set, the tiny study end to end
on Dask (a running scheduler and a LocalCluster), interrupted (SIGINT, kill -9 of a
worker) and resumed to the same bits, a re-run with nothing to do, and SLURM where a
one-node cluster answers."""

import copy
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from conftest import tiny_heap_config
from heapflow.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "examples" / "study_tiny.toml"
PAPER = ROOT / "examples" / "study_paper.toml"


def _datasets(path):
    out = {}
    with h5py.File(path, "r") as f:
        f.visititems(lambda n, o: out.__setitem__(n, o[()])
                     if isinstance(o, h5py.Dataset) else None)
    return out


def _same_datasets(a, b) -> list[str]:
    da, db = _datasets(a), _datasets(b)
    bad = sorted(set(da) ^ set(db))
    bad += [k for k in da if k in db and not (da[k].shape == db[k].shape and np.array_equal(
        da[k], db[k], equal_nan=da[k].dtype.kind == "f"))]
    return bad


# --- schema and plan ----------------------------------------------------------------


def test_paper_matrix_plan_and_its_saving():
    from heapflow.study import load_study, plan_study

    plan = plan_study(load_study(PAPER))
    kinds = [r.kind for r in plan.runs]
    assert kinds.count("prepare") == 15 and kinds.count("transition") == 30
    assert kinds.count("steady") == 15
    # dependency order: every branch comes after the preparation it branches from
    order = {r.name: k for k, r in enumerate(plan.runs)}
    assert all(order[r.after] < order[r.name] for r in plan.runs if r.after)
    assert {r.after for r in plan.runs if r.name.startswith("q35_to")} == {
        f"prepare_q35_s{s}" for s in range(1, 6)}
    # without branching each of the 45 runs prepares its own heap (0.05 s + 3 s)
    assert plan.unbranched["runs"] == 45
    prep = 0.05 + 3.0
    assert plan.unbranched["simulated_s"] == pytest.approx(45 * (prep + 10.0))
    assert plan.simulated_s() == pytest.approx(15 * prep + 45 * 10.0, abs=1e-3)
    assert plan.particle_steps() < plan.unbranched["particle_steps"]
    # one box: every run has the largest needed height and the same insertion interval
    assert {r.config["geometry"]["height"] for r in plan.runs} == {plan.height}
    assert {r.config["feeder"]["interval_steps"] for r in plan.runs} == {plan.interval_steps}


def test_study_keys_are_named(tmp_path):
    from heapflow.study import load_study, plan_study

    p = tmp_path / "s.toml"
    p.write_text(TINY.read_text().replace("steady = true", "stedy = true"))
    with pytest.raises(ConfigError, match=r"study\.stedy: unknown key \(did you mean 'steady'"):
        load_study(p)
    p.write_text(TINY.read_text().replace('"11 cm^2/s", "35', '"11 cm^2", "35'))
    with pytest.raises(ConfigError, match=r"study\.rates\.0"):
        load_study(p)
    p.write_text(TINY.read_text().replace('transitions = "all"',
                                          'transitions = [["11 cm^2/s", "69 cm^2/s"]]'))
    with pytest.raises(ConfigError, match="study.transitions: 69 cm\\^2/s is not one of"):
        plan_study(load_study(p))
    p.write_text(TINY.read_text().replace('drop_height = "3 cm"', 'drop_hight = "3 cm"'))
    with pytest.raises(ConfigError, match=r"feeder\.drop_hight: unknown key"):
        plan_study(load_study(p))


def test_dry_run_prints_the_runs_the_saving_and_an_estimate(capsys):
    from heapflow.cli import main

    assert main(["study", str(TINY), "--dry-run", "--threads", "1"]) == 0
    out = capsys.readouterr().out
    assert "6 runs = 2 preparations + 2 transitions + 2 steady" in out, out
    assert "q35_to_q11_s0" in out and "prepare_q35_s0" in out
    assert "without branching:   4 runs" in out and "branching saves" in out
    assert "estimated wall time" in out
    assert max(len(line) for line in out.splitlines()) <= 80
    # a run's row is one line: name, the run it branches from, seconds, work, estimate
    assert re.search(r"\n +5 q35_to_q11_s0 +prepare_q35_s0 +0\.1 s +[0-9.e+]+ +[0-9.]+ s\n",
                     out), out


def test_dry_run_with_more_threads_than_cores(capsys, monkeypatch):
    """resources.threads above this machine's cores (the paper study's 4 on 2 cores): the
    calibration runs with the cores there are (numba refuses more), and says so."""
    import heapflow.workflows
    from heapflow.cli import main

    asked = []
    monkeypatch.setattr(heapflow.workflows, "calibrate",
                        lambda threads, n: asked.append(threads) or 1e6)
    many = (os.cpu_count() or 1) + 1
    assert main(["study", str(TINY), "--dry-run", "--threads", str(many)]) == 0
    out = capsys.readouterr().out
    assert asked == [os.cpu_count() or 1]
    assert f"this machine has {asked[0]} core(s), a run is given {many})" in out
    assert "1e+06 particle-steps/s per run" in out


# --- the branch operation -------------------------------------------------------------


def test_a_branch_is_bit_for_bit_the_run_from_the_start(tmp_path):
    from heapflow.heap.run import branch_run, keep_change_checkpoint, resolve_config, run_heap

    full = tiny_heap_config(run={"duration": 0.02})
    r = resolve_config(copy.deepcopy(full))
    full["geometry"]["height"] = r.geometry.height
    full["feeder"]["interval_steps"] = r.feeder.interval_steps
    prep = copy.deepcopy(full)
    prep["feed"]["q2"] = prep["feed"]["q1"]
    prep["run"]["duration"] = r.dt
    run_heap(full, tmp_path / "ordinary", progress=False)
    run_heap(prep, tmp_path / "prep", progress=False)
    keep_change_checkpoint(tmp_path / "prep")
    branch_run(tmp_path / "prep", full, tmp_path / "branch", progress=False)
    assert _same_datasets(tmp_path / "ordinary" / "run.h5", tmp_path / "branch" / "run.h5") == []
    with h5py.File(tmp_path / "branch" / "run.h5") as f:
        rec = json.loads(f.attrs["branched_from"])
        prov = json.loads(f.attrs["provenance"])
        assert f.attrs["q2"] == pytest.approx(35e-4) and f.attrs["complete"] == 1
    assert rec["source"] == str((tmp_path / "prep").resolve()) and rec["t"] == 0.0
    assert prov["branched_from"] == rec
    # the branch is an ordinary run directory: heapflow analyze reads it
    from heapflow.analysis.pipeline import analyze_runs

    ds = analyze_runs([tmp_path / "branch"], window=0.02, progress=False)
    assert float(ds.attrs["q2"]) == pytest.approx(35e-4)
    # a branch that changes the physics is refused naming the key
    bad = copy.deepcopy(full)
    bad["contact"]["restitution"] = 0.7
    with pytest.raises(ConfigError, match="contact.restitution"):
        branch_run(tmp_path / "prep", bad, tmp_path / "bad", progress=False)
    # and one whose feed differs before t = 0
    bad = copy.deepcopy(full)
    bad["feed"]["q1"] = 20e-4
    with pytest.raises(ConfigError, match="schedules differ before t = 0"):
        branch_run(tmp_path / "prep", bad, tmp_path / "bad", progress=False)


# --- refusals -------------------------------------------------------------------------


def test_a_changed_key_of_a_made_run_is_refused(tmp_path):
    import tomli_w

    from heapflow.study import load_study, plan_study
    from heapflow.study.execute import run_study

    study = load_study(TINY)
    plan = plan_study(study)
    out = tmp_path / "study"
    run = plan.runs[2]
    made = copy.deepcopy(run.config)
    made["contact"]["restitution"] = 0.7  # as if the study had been made with another base
    (out / "runs" / run.name).mkdir(parents=True)
    (out / "runs" / run.name / "config.toml").write_text(tomli_w.dumps(made))
    (out / "study.json").write_text(json.dumps({"format": "heapflow-study-1"}))
    with pytest.raises(ConfigError) as exc:
        run_study(study, out, echo=lambda s: None)
    msg = str(exc.value)
    assert f"would change the run {run.name}" in msg and "contact.restitution" in msg
    assert "\n" not in msg
    assert not (out / "runs" / plan.runs[0].name).exists()  # nothing was run


def test_a_second_study_on_the_folder_is_refused(tmp_path):
    from heapflow.io.lock import RunLock
    from heapflow.study.execute import run_study

    out = tmp_path / "study"
    with RunLock(out, what="study"):
        with pytest.raises(ConfigError, match="in use by another heapflow study"):
            run_study(TINY, out, echo=lambda s: None)


def test_a_branch_whose_source_a_sibling_holds_is_started_again(tmp_path, monkeypatch):
    """A branch refused because a writer holds its source's lock (siblings share it since
    branches take a reader's lock; a preparation resumed elsewhere does not) is started
    again; any other failure is not."""
    from heapflow.study import execute

    src, rd = tmp_path / "runs" / "prepare_q11_s0", tmp_path / "runs" / "steady_q11_s0"
    rd.mkdir(parents=True)
    (tmp_path / "logs").mkdir()
    (rd / "run.h5").write_bytes(b"made")
    spec = {"name": "steady_q11_s0", "kind": "steady", "config": str(tmp_path / "c.toml"),
            "rundir": str(rd), "source": str(src), "threads": 1,
            "log": str(tmp_path / "logs" / "steady_q11_s0.txt")}
    calls = []

    def launch(spec, cmd, replies):
        calls.append(cmd)
        rc, line = replies[len(calls) - 1]
        with open(spec["log"], "a") as f:
            f.write(line + "\n")
        return rc, 1.0

    busy = (2, f"heapflow: error: {src}: in use by another heapflow run (pid 1 on vm)")
    monkeypatch.setattr(execute, "_launch", lambda s, c: launch(s, c, [busy, busy,
                                                                       (0, "run written")]))
    res = execute.execute_run(spec)
    assert len(calls) == 3 and res["cpu_s"] == 3.0 and res["rc"] == 0
    assert all(c[3:5] == ["branch", str(src)] for c in calls)
    calls.clear()
    monkeypatch.setattr(execute, "_launch", lambda s, c: launch(s, c, [
        (2, f"heapflow: error: {rd}: in use by another heapflow run"), (0, "")]))
    with pytest.raises(execute.StudyFailed, match="steady_q11_s0: exit status 2"):
        execute.execute_run(spec)
    assert len(calls) == 1


# --- the tiny study end to end (slow) ------------------------------------------------


def _study(out, *extra, env=None, **kw):
    cmd = [sys.executable, "-m", "heapflow.cli", "study", str(TINY), "-o", str(out),
           "--threads", "1", "--workers", "2", *extra]
    return subprocess.run(cmd, capture_output=True, text=True, env=env, **kw)


def _results(out):
    res = json.loads((out / "study_results.json").read_text())
    res.pop("provenance")
    return res


def _code(out):
    """The digest of heapflow's source that analysed the study in ``out``."""
    return json.loads((out / "study.json").read_text())["analysis"]["study"]["code"]


def _assert_same_results(ref, out):
    """``out``'s results equal ``ref``'s, both computed by the code in the tree now: each
    study is run again (nothing to run; its analysis is redone where heapflow's source
    changed since it was made, as when another session edits the analysis between the
    reference study and this test's), until both were analysed by the same source."""
    for _ in range(3):
        for d in (ref, out):
            p = _study(d)
            assert p.returncode == 0, p.stderr[-2000:]
            assert "6 finished already, 0 to run" in p.stdout
        if _code(ref) == _code(out):
            break
    assert _code(ref) == _code(out)
    assert _results(out) == _results(ref)


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    """The tiny study through --scheduler dask on a LocalCluster started here."""
    distributed = pytest.importorskip("distributed")
    out = tmp_path_factory.mktemp("study") / "tiny"
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1,
                                  dashboard_address=None) as cluster:
        t0 = time.monotonic()
        p = _study(out, "--scheduler", "dask", "--address", cluster.scheduler_address,
                   "--json")
        wall = time.monotonic() - t0
    assert p.returncode == 0, p.stderr[-2000:]
    return out, wall, p


@pytest.mark.slow
def test_tiny_study_end_to_end_and_a_rerun_with_nothing_to_do(uninterrupted):
    out, wall, p = uninterrupted
    obj = json.loads(p.stdout)
    names = [t["name"] for t in obj["transitions"]]
    assert names == ["q11_to_q35", "steady_q11", "q35_to_q11", "steady_q35"]
    assert obj["pooled"]["n_points"] > 0 and obj["pooled"]["n_points"] == \
        obj["pooled"]["subsets"]["all"]["n_points"]
    assert obj["transitions"][0]["q2"] == {"value": pytest.approx(35e-4), "unit": "m^2/s"}
    # every run is an ordinary, complete run directory; branches name their source
    for name in ("prepare_q11_s0", "q11_to_q35_s0", "steady_q35_s0"):
        with h5py.File(out / "runs" / name / "run.h5") as f:
            assert f.attrs["complete"] == 1
            if not name.startswith("prepare"):
                assert json.loads(f.attrs["branched_from"])["source"].endswith(
                    "prepare_q" + name.split("_q")[1].split("_")[0] + "_s0"
                    if name.startswith("steady") else "prepare_q11_s0")
    import xarray as xr

    with xr.open_dataset(out / "study.nc") as ds:
        assert list(ds["transition"].values) == names
        assert ds["A"].attrs["units"] == "m^2/s" and "history" in ds.attrs
    for fig in ("collapse", "profiles"):
        assert (out / "figures" / f"{fig}.png").stat().st_size > 10_000
    state = (out / "study.json").read_text()
    import resource

    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    again = _study(out, "--json")
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    rerun = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    first = sum(r["cpu_s"] for r in json.loads(state)["runs"].values())
    assert again.returncode == 0, again.stderr[-2000:]
    assert "6 finished already, 0 to run" in again.stderr
    assert "nothing changed" in again.stderr
    assert json.loads(again.stdout)["pooled"] == obj["pooled"]
    assert json.loads((out / "study.json").read_text())["runs"] == json.loads(state)["runs"]
    # CPU time: the machine is shared, so wall times are the neighbours' as much as ours
    assert rerun < 0.1 * first, (rerun, first, wall)


def _wait_for(cond, timeout=240.0):
    t0 = time.monotonic()
    while not cond():
        if time.monotonic() - t0 > timeout:
            raise AssertionError("timed out")
        time.sleep(0.2)


def _run_pid(rundir):
    """The pid of this test's 'heapflow.cli branch' process writing ``rundir``, and its
    parent's (the Dask worker that started it), or None: no other process is touched."""
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
            stat = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if b"heapflow.cli" in cmd and b"branch" in cmd and str(rundir).encode() in cmd:
            return int(pid), int(stat[1])
    return None


RESUMED = "resumed from the checkpoint"
#: a run stopped by a signal with a checkpoint: Ctrl-C of the study reaches a run as
#: SIGINT, or as SIGTERM when its worker died of the SIGINT first (PR_SET_PDEATHSIG)
STOPPED = "stopped by SIG(?:INT|TERM)"


def _log_steps(rundir, pattern) -> list[int]:
    """The steps of the run log's lines '<pattern> at step N' (a regular expression:
    RESUMED, STOPPED, ...)."""
    log = rundir / "log.txt"
    text = log.read_text(errors="replace") if log.is_file() else ""
    return [int(m) for m in re.findall(pattern + r" at step (\d+)", text)]


def _stepping_branch(out, before: dict) -> Path | None:
    """A branch of the study in ``out`` whose process runs and that has started stepping
    since ``before`` (name -> its count of 'resumed from the checkpoint' lines then)."""
    for rd in sorted((out / "runs").glob("*_s0")):
        if rd.name.startswith("prepare"):
            continue
        if len(_log_steps(rd, RESUMED)) > before.get(rd.name, 0) \
                and _run_pid(rd) is not None:
            return rd
    return None


def _resume_counts(out) -> dict:
    return {rd.name: len(_log_steps(rd, RESUMED))
            for rd in (out / "runs").glob("*")}


@pytest.mark.slow
def test_interrupted_tiny_study_resumes_to_the_same_bits(uninterrupted, tmp_path):
    """SIGINT of the whole study (Ctrl-C; a run sees SIGINT, or SIGTERM when its worker died
    of the SIGINT first) while a branch is half-way, then kill -9 of the
    Dask worker running a branch half-way; the runs stop with a checkpoint after the
    change, the next studies resume them from it, and every run.h5 dataset and every
    result equal the uninterrupted study's."""
    ref, _, _ = uninterrupted
    out = tmp_path / "tiny"
    cmd = [sys.executable, "-m", "heapflow.cli", "study", str(TINY), "-o", str(out),
           "--threads", "1", "--workers", "2"]
    # 1. SIGINT to the whole study (as Ctrl-C) once a branch has stepped a little (a
    # branch is 10 000 steps: a second or two on a quiet machine, more when loaded)
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                         start_new_session=True)
    _wait_for(lambda: (out / "runs").is_dir() and _stepping_branch(out, {}) is not None,
              timeout=900)
    time.sleep(0.2)
    os.killpg(p.pid, signal.SIGINT)
    p.wait(300)
    assert p.returncode != 0
    state = json.loads((out / "study.json").read_text())
    assert any(r["status"] != "done" for r in state["runs"].values())
    stopped = {rd.name: _log_steps(rd, STOPPED) for rd in (out / "runs").glob("*")}
    starts = {rd.name: _log_steps(rd, RESUMED)
              for rd in (out / "runs").glob("*")}
    # a branch stopped half-way: after the step it started from (the change)
    assert any(stopped[n] and stopped[n][-1] > starts[n][0] for n in stopped), stopped
    # 2. resumed; kill -9 the worker of a branch that has stepped for a while
    before = _resume_counts(out)
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                         start_new_session=True)
    try:
        pids, seen = None, dict(before)
        while pids is None:  # a branch that ends before it is caught: take the next one
            _wait_for(lambda: _stepping_branch(out, seen) is not None, timeout=900)
            killed = _stepping_branch(out, seen)
            time.sleep(0.2)
            pids = _run_pid(killed)
            seen[killed.name] = len(_log_steps(killed, RESUMED))
        os.kill(pids[1], signal.SIGKILL)  # the worker; its run gets SIGTERM (pdeathsig)
        text = p.communicate(timeout=1800)[0].decode()
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGTERM)
    if p.returncode != 0:  # the killed worker's run failed: the next study resumes it
        again = _study(out)
        assert again.returncode == 0, (text[-1500:], again.stdout[-1500:])
    # the run stopped with a checkpoint past where it had resumed, and went on from it
    term = _log_steps(killed, "stopped by SIGTERM")
    res = _log_steps(killed, RESUMED)
    assert term and term[-1] > res[before.get(killed.name, 0)], (term, res)
    assert res[-1] == term[-1], (term, res)
    for name, steps in stopped.items():
        if steps:
            assert steps[-1] in _log_steps(out / "runs" / name, RESUMED)
    for name in json.loads((ref / "study.json").read_text())["runs"]:
        assert _same_datasets(ref / "runs" / name / "run.h5",
                              out / "runs" / name / "run.h5") == [], name
    _assert_same_results(ref, out)


def _slurm_reason() -> str:
    """Why the SLURM tests cannot run here ('' when a controller answers with an idle
    node). Starts nothing: benchmarks/slurm_one_node.sh sets up a one-node cluster."""
    missing = [c for c in ("sinfo", "sbatch", "squeue", "scontrol", "slurmctld")
               if shutil.which(c) is None]
    if missing:
        return (f"SLURM is not installed ({', '.join(missing)} not found; apt-get install "
                "slurm-wlm munge, then benchmarks/slurm_one_node.sh)")
    try:
        p = subprocess.run(["sinfo", "-h", "-o", "%T"], capture_output=True, text=True,
                           timeout=20)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return f"sinfo failed: {exc}"
    if p.returncode != 0 or "idle" not in p.stdout:
        return ("no SLURM controller with an idle node answers (sinfo: "
                f"{(p.stderr or p.stdout).strip()[:120]}); benchmarks/slurm_one_node.sh "
                "sets up a one-node cluster (docs/study.md)")
    return ""


def test_the_slurm_skip_names_what_is_missing(monkeypatch):
    monkeypatch.setattr(shutil, "which", lambda c: None if c in ("sbatch", "squeue") else c)
    assert _slurm_reason().startswith("SLURM is not installed (sbatch, squeue not found")


@pytest.mark.slow
def test_the_slurm_skip_names_a_controller_that_does_not_answer(monkeypatch, tmp_path):
    """A configured cluster whose controller is down (here: a port nobody listens on)."""
    if shutil.which("sinfo") is None:
        pytest.skip("sinfo is not installed (apt-get install slurm-wlm)")
    conf = tmp_path / "slurm.conf"
    conf.write_text("ClusterName=down\nSlurmctldHost=localhost(127.0.0.1)\n"
                    "SlurmctldPort=1\nNodeName=localhost CPUs=1\n"
                    "PartitionName=p Nodes=localhost Default=YES\n")
    monkeypatch.setenv("SLURM_CONF", str(conf))
    reason = _slurm_reason()
    assert reason.startswith("no SLURM controller with an idle node answers (sinfo: ")
    assert "Unable to contact slurm controller" in reason
    assert reason.endswith("benchmarks/slurm_one_node.sh sets up a one-node cluster "
                           "(docs/study.md)")


@pytest.fixture(scope="module")
def slurm():
    """Skip (naming why) where no SLURM controller answers; asked only when a SLURM test
    runs (sinfo can wait ~20 s for a controller that is configured but down)."""
    reason = _slurm_reason()
    if reason:
        pytest.skip(reason)


def _slurm_jobs(ids) -> dict[str, str]:
    """The state of every task of the SLURM jobs ``ids`` (scontrol keeps finished jobs
    for MinJobAge seconds): 'JOBID_TASK' or 'JOBID' -> JobState."""
    out = {}
    for jid in ids:
        p = subprocess.run(["scontrol", "-o", "show", "job", str(jid)], capture_output=True,
                           text=True, timeout=30)
        for line in p.stdout.splitlines():
            f = dict(kv.split("=", 1) for kv in line.split() if "=" in kv)
            key = f.get("ArrayJobId", f.get("JobId"))
            if f.get("ArrayTaskId"):
                key = f"{key}_{f['ArrayTaskId']}"
            out[key] = f.get("JobState", "?")
    return out


@pytest.mark.slow
def test_tiny_study_on_slurm(slurm, uninterrupted, tmp_path):
    """--scheduler slurm: dask-jobqueue's SLURMCluster, two jobs of one worker; every run
    ran inside one of those SLURM jobs, and the results are the uninterrupted study's."""
    pytest.importorskip("dask_jobqueue")
    ref, _, _ = uninterrupted
    out = tmp_path / "tiny"
    p = _study(out, "--scheduler", "slurm", timeout=1800)
    assert p.returncode == 0, p.stderr[-2000:] + p.stdout[-2000:]
    assert "scheduler: slurm" in p.stdout
    runs = json.loads((out / "study.json").read_text())["runs"]
    jobs = {r.get("job") for r in runs.values()}
    assert len(runs) == 6 and all(j and j.startswith("slurm:") for j in jobs), runs
    assert set(_slurm_jobs(j.split(":")[1] for j in jobs).values()) <= {
        "CANCELLED", "COMPLETED", "RUNNING", "COMPLETING"}  # the workers' jobs, now ended
    for j in jobs:  # the jobs' output in the study's logs, not in the current folder
        jid = j.split(":")[1]
        assert (out / "logs" / "slurm" / f"dask-worker-{jid}.err").is_file(), jid
        assert not (Path.cwd() / f"slurm-{jid}.out").exists()
    for name in runs:
        assert _same_datasets(ref / "runs" / name / "run.h5",
                              out / "runs" / name / "run.h5") == [], name
    _assert_same_results(ref, out)


@pytest.mark.slow
def test_tiny_study_as_sbatch_job_arrays(slurm, uninterrupted, tmp_path):
    """--sbatch: the two job arrays submitted with the written submit.sh complete (every
    array task COMPLETED, the branches after the preparations), and the study run again
    afterwards finds all six runs finished (digests recorded) and pools them into the
    uninterrupted study's results."""
    ref, _, _ = uninterrupted
    out, folder = tmp_path / "tiny", tmp_path / "sbatch"
    p = _study(out, "--sbatch", str(folder))
    assert p.returncode == 0, p.stderr[-2000:]
    for f in ("prepare.sbatch", "branch.sbatch", "submit.sh"):
        assert f"wrote {folder / f}" in p.stdout
    assert "#SBATCH --array=0-1" in (folder / "prepare.sbatch").read_text()
    assert "#SBATCH --array=0-3" in (folder / "branch.sbatch").read_text()
    sub = subprocess.run(["bash", str(folder / "submit.sh")], capture_output=True, text=True,
                         timeout=60)
    assert sub.returncode == 0, sub.stderr
    prep = sub.stdout.split("prepare: job ")[1].split()[0]
    branch = sub.stdout.split("branch: job ")[1].split()[0]
    try:
        _wait_for(lambda: not subprocess.run(
            ["squeue", "-h", "-j", f"{prep},{branch}"], capture_output=True,
            text=True).stdout.strip(), timeout=1500)
    finally:
        subprocess.run(["scancel", prep, branch], capture_output=True)
    states = _slurm_jobs([prep, branch])
    assert states == {f"{prep}_{k}": "COMPLETED" for k in range(2)} | {
        f"{branch}_{k}": "COMPLETED" for k in range(4)}, states
    for k in range(4):
        log = (out / "logs" / f"heapflow-branch-{k}.out").read_text()
        assert ": done in " in log, log[-500:]
    again = _study(out, "--scheduler", "local", "--json")
    assert again.returncode == 0, again.stderr[-2000:]
    assert "6 finished already, 0 to run" in again.stderr
    for name in json.loads((ref / "study.json").read_text())["runs"]:
        assert _same_datasets(ref / "runs" / name / "run.h5",
                              out / "runs" / name / "run.h5") == [], name
    _assert_same_results(ref, out)
