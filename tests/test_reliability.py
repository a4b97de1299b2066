"""Runs that cannot be lost or corrupted: the run-directory lock, write errors (ENOSPC)
at a run.h5 append and at a checkpoint, an unreadable newest checkpoint, a run.h5 cut
short, NaN and lost particles, named dimensions and provenance in run.h5.

Each fault is injected into the tiny heap of tests/test_scene_pin.py; "bitwise" means the
pin's digest (last snapshot, fields, feed record, static bed) of the resumed run equals
that of an uninterrupted run.
"""

import errno
import inspect
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from heapflow.errors import ConfigError, DataFileError, HeapflowError, SimulationError
from heapflow.heap import run_heap
from heapflow.heap.scene import HeapScene
from heapflow.io import checkpoint as ckmod
from heapflow.io.checkpoint import checkpoint_path, previous_path, read_checkpoint
from heapflow.io.store import RunStoreWriter
from test_scene_pin import pin_config, run_digest

DURATION = 0.03


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The uninterrupted run and its digest."""
    out = tmp_path_factory.mktemp("ref") / "run"
    run_heap(pin_config(DURATION), out, progress=False)
    return out, run_digest(out)


def fail_once(monkeypatch, target, name, after: int, exc: Exception):
    """Make ``target.name`` raise ``exc`` on its call number ``after`` (1-based)."""
    original = getattr(target, name)
    calls = {"n": 0}

    def failing(*a, **k):
        calls["n"] += 1
        if calls["n"] == after:
            raise exc
        return original(*a, **k)

    static = isinstance(inspect.getattr_static(target, name), staticmethod)
    monkeypatch.setattr(target, name, staticmethod(failing) if static else failing)
    return calls


ENOSPC = OSError(errno.ENOSPC, "No space left on device")


def test_enospc_at_a_run_file_append_keeps_the_checkpoint_and_resumes_bitwise(
        tmp_path, monkeypatch, reference):
    out = tmp_path / "run"
    with monkeypatch.context() as m:
        fail_once(m, RunStoreWriter, "_append", after=12, exc=ENOSPC)
        with pytest.raises(DataFileError, match="cannot write the run file.*--resume") as e:
            run_heap(pin_config(DURATION), out, progress=False)
    assert "\n" not in str(e.value)
    read_checkpoint(checkpoint_path(out))  # the last good checkpoint is readable
    run_heap(pin_config(DURATION), out, progress=False, resume=True)
    assert "dropped what run.h5 held past the checkpoint" in (out / "log.txt").read_text()
    assert run_digest(out) == reference[1]


def test_enospc_at_a_checkpoint_keeps_the_previous_and_resumes_bitwise(
        tmp_path, monkeypatch, reference):
    out = tmp_path / "run"
    with monkeypatch.context() as m:
        fail_once(m, ckmod, "_write_group", after=5, exc=ENOSPC)  # the 3rd checkpoint
        with pytest.raises(DataFileError, match="cannot write the checkpoint.*ENOSPC"):
            run_heap(pin_config(DURATION), out, progress=False)
    _, _, meta = read_checkpoint(checkpoint_path(out))
    assert meta["step"] > 0 and not meta["complete"]
    assert not list((out / "checkpoint").glob(".*tmp"))  # no half-written file left
    run_heap(pin_config(DURATION), out, progress=False, resume=True)
    assert run_digest(out) == reference[1]


def interrupted_run(tmp_path, monkeypatch) -> Path:
    """A run stopped by ENOSPC at a run.h5 append after two checkpoints (the run makes
    15 appends to t = 0, where it writes its second checkpoint, and 30 in all)."""
    out = tmp_path / "run"
    with monkeypatch.context() as m:
        fail_once(m, RunStoreWriter, "_append", after=20, exc=ENOSPC)
        with pytest.raises(DataFileError):
            run_heap(pin_config(DURATION), out, progress=False)
    assert previous_path(checkpoint_path(out)).is_file()
    return out


@pytest.mark.slow
def test_an_unreadable_newest_checkpoint_falls_back_to_the_previous(
        tmp_path, monkeypatch, reference):
    out = interrupted_run(tmp_path, monkeypatch)
    newest = checkpoint_path(out)
    newest.write_bytes(newest.read_bytes()[:1000])  # cut short by a crash
    run_heap(pin_config(DURATION), out, progress=False, resume=True)
    log = (out / "log.txt").read_text()
    assert "resumed from the previous checkpoint" in log
    assert run_digest(out) == reference[1]


@pytest.mark.slow
def test_a_run_file_shorter_than_its_header_is_repaired_on_resume(
        tmp_path, monkeypatch, reference):
    out = interrupted_run(tmp_path, monkeypatch)
    run_file = out / "run.h5"
    size = run_file.stat().st_size
    # rows written after the checkpoint whose data never reached the disk
    with h5py.File(run_file, "a") as f:
        g = f["snapshots"].create_group("999999")
        g.create_dataset("junk", data=np.random.default_rng(0).random(200_000))
    os.truncate(run_file, size)
    with pytest.raises(OSError, match="truncated file"):
        h5py.File(run_file, "r")
    run_heap(pin_config(DURATION), out, progress=False, resume=True)
    assert "shorter than its header says" in (out / "log.txt").read_text()
    assert run_digest(out) == reference[1]


@pytest.mark.slow
def test_two_runs_on_one_directory_the_second_is_refused_the_first_unharmed(
        tmp_path, reference):
    out = tmp_path / "run"
    code = ("import sys; sys.path.insert(0, 'tests'); from test_scene_pin import pin_config;"
            "from heapflow.heap import run_heap;"
            f"run_heap(pin_config({DURATION}), {str(out)!r}, progress=False)")
    root = Path(__file__).resolve().parents[1]
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=root)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            lock = out / ".lock"
            if lock.is_file() and str(proc.pid) in lock.read_text():
                break
            time.sleep(0.05)
        else:
            pytest.fail("the first run never took the lock")
        for kw in ({"resume": True}, {"overwrite": True}):
            with pytest.raises(ConfigError, match=f"in use by .*pid {proc.pid}"):
                run_heap(pin_config(DURATION), out, progress=False, **kw)
    finally:
        assert proc.wait(timeout=300) == 0
    assert run_digest(out) == reference[1]
    # the lock is free again once the run is over
    run_heap(pin_config(DURATION), out, progress=False, resume=True)


def test_resume_of_a_missing_directory_is_an_error(tmp_path):
    with pytest.raises(ConfigError, match="does not exist; nothing to resume"):
        run_heap(pin_config(DURATION), tmp_path / "nowhere", progress=False, resume=True)
    assert not (tmp_path / "nowhere").exists()


def inject_at(monkeypatch, step: int, fn):
    """Call ``fn(scene)`` once, just before the scene's operations at the first event
    step >= ``step``."""
    original = HeapScene.run_events
    done = {"flag": False}

    def events(self):
        if not done["flag"] and self.step >= step:
            done["flag"] = True
            fn(self)
        return original(self)

    monkeypatch.setattr(HeapScene, "run_events", events)


def test_a_nan_velocity_stops_the_run_naming_the_particle_and_step(tmp_path, monkeypatch):
    out = tmp_path / "run"
    victim = {}

    def poison(scene):
        st = scene.engine.sim.state
        victim["id"] = int(st.ids[3])
        st.velocity[3, 2] = np.nan

    inject_at(monkeypatch, 3000, poison)
    with pytest.raises(HeapflowError) as e:
        run_heap(pin_config(DURATION), out, progress=False)
    msg = str(e.value)
    assert f"particle {victim['id']}" in msg and "not finite" in msg and "step " in msg
    assert "\n" not in msg
    _, _, meta = read_checkpoint(checkpoint_path(out))
    assert meta["step"] < 3200  # the last good checkpoint is from before the fault


@pytest.mark.parametrize("policy", ["error", "warn", "ignore"])
def test_a_particle_shot_out_of_the_box_follows_the_lost_policy(tmp_path, monkeypatch,
                                                                policy, capsys):
    out = tmp_path / "run"
    victim = {}

    def shoot(scene):
        st = scene.engine.sim.state
        victim["id"] = int(st.ids[5])
        st.position[5] = (0.2, 0.006, 0.02)  # 16 cm beyond the endwall
        st.velocity[5] = (50.0, 0.0, 0.0)

    inject_at(monkeypatch, 3000, shoot)
    cfg = pin_config(DURATION)
    cfg["run"]["lost"] = policy
    if policy == "error":
        from heapflow.cli import exit_status

        with pytest.raises(SimulationError, match=f"particle {victim.get('id', '')}") as e:
            run_heap(cfg, out, progress=False)
        assert exit_status(e.value) == 1  # a run that failed, as README says; not usage
        return
    run_heap(cfg, out, progress=False)
    with h5py.File(out / "run.h5") as f:
        assert int(f.attrs["n_lost"]) == 1
        last = f["snapshots"][sorted(f["snapshots"])[-1]]
        assert victim["id"] not in set(last["ids"][()])
        assert np.all(last["position"][()][:, 0] < 0.05)
    log = (out / "log.txt").read_text()
    assert "1 lost" in log
    assert (f"particle {victim['id']}: left the box" in log) == (policy == "warn")
    # analyze says what the run lost, whatever the policy
    from heapflow.cli import main

    capsys.readouterr()
    assert main(["analyze", str(out), "-o", str(tmp_path / "f.nc"), "--quiet"]) == 0
    text = " ".join(capsys.readouterr().out.split())  # the notes are wrapped at 80 columns
    assert f"1 particle(s) were lost from the box during the run (run.lost = '{policy}')" \
        in text


def test_contacts_too_soft_for_the_impacts_are_warned_about(tmp_path, capsys):
    """collision_time = 3 ms (30x the paper's): the run finishes, its log and the command
    line warn about the overlap, and analyze repeats it."""
    import tomli_w

    from heapflow.cli import main

    cfg = pin_config(DURATION)
    cfg["contact"]["collision_time"] = 3e-3
    config = tmp_path / "soft.toml"
    config.write_text(tomli_w.dumps(cfg))
    out = tmp_path / "run"
    assert main(["simulate", str(config), "-o", str(out), "--quiet"]) == 0
    res = capsys.readouterr()
    with h5py.File(out / "run.h5") as f:
        overlap = float(f.attrs["max_overlap"])
    assert overlap > 0.1
    assert "warning: the largest overlap reached" in (out / "log.txt").read_text()
    assert f"the largest overlap reached {100 * overlap:.3g} % of a radius" in res.err
    assert main(["analyze", str(out), "-o", str(tmp_path / "f.nc"), "--quiet"]) == 0
    assert "the contacts are too soft" in " ".join(capsys.readouterr().out.split())


def test_run_file_has_named_dimensions_provenance_and_health(reference):
    import xarray as xr

    out, _ = reference
    ds = xr.open_dataset(out / "run.h5", group="fields")
    assert set(ds["surface_height"].dims) == {"t", "x_surface"}
    assert ds["velocity_x"].dims == ("t", "x", "z")
    assert ds["velocity_x"].attrs["units"] == "m/s" and ds["t"].attrs["units"] == "s"
    ds.close()
    with h5py.File(out / "run.h5") as f:
        prov = json.loads(f.attrs["provenance"])
        assert prov["heapflow_version"] and prov["seed"] == 0 and prov["numpy"]
        assert prov["config"]["geometry"]["width"] == pytest.approx(0.04)
        assert f.attrs["finished"] and int(f.attrs["n_lost"]) == 0
        v_max = float(f.attrs["max_speed"])
        assert 0 < v_max < 5.0
        # the overlap (relative to the smaller radius) of an undamped head-on impact at
        # twice the largest speed, t_c = 4e-4 s, r_min = 0.9 mm: about 0.38 here; the
        # seeds 0-5 gave 0.05-0.13 (the trajectory decides which impact is the hardest)
        bound = 2 * v_max * 4e-4 / (math.pi * 0.9e-3)
        assert 0 < float(f.attrs["max_overlap"]) < bound


def test_a_stray_particle_does_not_stretch_the_cell_grid():
    from heapflow import dem
    from heapflow.engines import box_walls

    rng = np.random.default_rng(1)
    pos = np.column_stack([rng.uniform(0.002, 0.038, 400), rng.uniform(0.002, 0.010, 400),
                           rng.uniform(0.002, 0.030, 400)])
    sim = dem.Simulation(dem.State(), dem.Material(collision_time=4e-4),
                         box_walls(0.04, 0.012, 0.04))
    sim.add_particles(pos, 0.5e-3)
    sim.rebuild()
    cell = 1.0 / sim._inv_cell
    sim.state.position[7] = (31.0, 0.006, 0.01)  # far outside the box
    sim.state.position[8] = (np.nan, 0.006, 0.01)
    sim.rebuild()
    # the cells keep their size (a grid stretched to 31 m would hold the heap in a few
    # huge cells, and every pair search would visit all of it)
    assert 1.0 / sim._inv_cell == pytest.approx(cell)
    assert np.all(sim._dims * (1.0 / sim._inv_cell) < 0.06)


@pytest.mark.slow
@pytest.mark.parametrize("limit,what", [pytest.param(200_000, "snapshot 1", marks=pytest.mark.slow),
                                        pytest.param(250_000, "the rows", marks=pytest.mark.slow),
                                        (300_000, "the run file")])
def test_the_file_size_limit_mid_run_is_one_line_exit_1_and_resumes_bitwise(tmp_path,
                                                                             reference,
                                                                             limit, what):
    """A real write failure (RLIMIT_FSIZE, as `ulimit -f`), through the CLI: no traceback,
    no crash at exit, and the resumed run is the uninterrupted one. At 200 kB the limit
    falls in a snapshot, where HDF5 2.0's flush used to crash (exit 139, no message), and
    is caught before the write; at 300 kB inside a write HDF5 reports."""
    import resource

    import tomli_w

    config = tmp_path / "tiny.toml"
    config.write_text(tomli_w.dumps(pin_config(DURATION)))
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "heapflow.cli", "simulate", str(config), "-o", str(out),
           "--quiet"]
    code = "import sys; from heapflow.cli import main; sys.exit(main())"  # as the script
    cmd = [sys.executable, "-c", code, *cmd[3:]]

    def cap_file_size():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    res = subprocess.run(cmd, preexec_fn=cap_file_size, capture_output=True, text=True, timeout=300)
    assert res.returncode == 1, res.stderr[-2000:]
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert lines == [lines[0]] and f"cannot write {what}" in lines[0] and "--resume" in lines[0]
    res = subprocess.run([*cmd, "--resume"], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    assert run_digest(out) == reference[1]


# --- a resume never deletes (issue 28, item 1) ------------------------------------------

#: a child process that dies (os._exit, as kill -9: no cleanup runs) at one point of the
#: run's second checkpoint write (at t = 0; the first, at the start, is its previous)
CRASH_CHILD = """
import os, sys
sys.path.insert(0, "tests")
from test_scene_pin import pin_config
from heapflow.heap import run_heap
from heapflow.io import checkpoint as ck

point, out = sys.argv[1], sys.argv[2]
calls = {"keep": 0, "link": 0, "replace": 0}
real_keep, real_link, real_replace = ck.keep_previous, os.link, os.replace

def keep(path):
    calls["keep"] += 1
    if calls["keep"] == 1 and point == "before_keep":
        os._exit(137)
    real_keep(path)
    if calls["keep"] == 1 and point == "after_keep":
        os._exit(137)

def link(src, dst, *a, **k):
    real_link(src, dst, *a, **k)
    if str(dst).endswith(".state.prev.h5.link.tmp") and point == "after_link":
        os._exit(137)

def replace(src, dst, *a, **k):
    real_replace(src, dst, *a, **k)
    if str(dst).endswith(os.sep + "state.h5"):
        calls["replace"] += 1
        if calls["replace"] == 2 and point == "after_rename":
            os._exit(137)

ck.keep_previous, os.link, os.replace = keep, link, replace
run_heap(pin_config(float(sys.argv[3])), out, progress=False)
"""


# one crash point in the default set, the other three with the slow checks (CI runs both)
@pytest.mark.parametrize("point", [pytest.param("before_keep", marks=pytest.mark.slow),
                                   pytest.param("after_link", marks=pytest.mark.slow),
                                   pytest.param("after_keep", marks=pytest.mark.slow),
                                   "after_rename"])
def test_a_crash_at_any_point_of_a_checkpoint_write_resumes_bitwise(tmp_path, reference,
                                                                     point):
    out = tmp_path / "run"
    root = Path(__file__).resolve().parents[1]
    res = subprocess.run([sys.executable, "-c", CRASH_CHILD, point, str(out), str(DURATION)],
                         cwd=root, capture_output=True, text=True, timeout=300)
    assert res.returncode == 137, res.stderr[-2000:]
    ckdir = out / "checkpoint"
    assert (ckdir / "state.h5").is_file()  # never missing once written
    stale = sorted(p.name for p in ckdir.glob(".*tmp"))
    assert stale if point in ("before_keep", "after_link", "after_keep") else not stale
    run_heap(pin_config(DURATION), out, progress=False, resume=True)
    assert not list(ckdir.glob(".*tmp"))
    if stale:
        assert "temporary file(s) of interrupted checkpoint writes" in \
            (out / "log.txt").read_text()
    assert run_digest(out) == reference[1]


def test_a_resume_with_only_the_previous_checkpoint_continues_from_it(
        tmp_path, monkeypatch, reference):
    out = interrupted_run(tmp_path, monkeypatch)
    checkpoint_path(out).unlink()  # removed by a user who thought it bad
    run_file = (out / "run.h5").stat().st_size
    run_heap(pin_config(DURATION), out, progress=False, resume=True)
    log = (out / "log.txt").read_text()
    assert "checkpoint not found; resumed from the previous checkpoint" in log
    assert "new run" not in log.split("resumed from")[-1]
    assert run_file > 0 and run_digest(out) == reference[1]


def test_a_resume_without_any_checkpoint_deletes_nothing(tmp_path, monkeypatch):
    out = interrupted_run(tmp_path, monkeypatch)
    for p in (out / "checkpoint").iterdir():
        p.unlink()
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    with pytest.raises(ConfigError, match="no checkpoint to resume from.*nothing was "
                                          "changed.*--overwrite") as e:
        run_heap(pin_config(DURATION), out, progress=False, resume=True)
    assert "\n" not in str(e.value)
    after = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    assert after == before


# --- readers never stop a writer (issue 28, item 2) ----------------------------------------

READER_CHILD = """
import sys, time
import h5py, xarray as xr
path = sys.argv[1]
f = h5py.File(path, "r")  # h5py's defaults: a shared HDF5 file lock
ds = xr.open_dataset(path, group="fields")  # as docs/run_file.md advertises
print("open", int(f.attrs["complete"]), ds.sizes["t"], flush=True)
time.sleep(300)
"""


def test_a_reader_holding_run_h5_open_does_not_stop_the_run(tmp_path, monkeypatch,
                                                            reference):
    """A reader opens run.h5 in the middle of the run (with h5py's and xarray's defaults,
    which take HDF5's file lock) and keeps it open to the end: the run's appends go on."""
    out = tmp_path / "run"
    readers = []

    def open_reader(scene):
        r = subprocess.Popen([sys.executable, "-c", READER_CHILD, str(out / "run.h5")],
                             stdout=subprocess.PIPE, text=True)
        readers.append(r)
        assert r.stdout.readline().split()[:2] == ["open", "0"]

    try:
        with monkeypatch.context() as m:
            inject_at(m, 4000, open_reader)
            run_heap(pin_config(DURATION), out, progress=False)
        assert len(readers) == 1 and readers[0].poll() is None  # still holding the file
    finally:
        for r in readers:
            r.kill()
            r.wait()
    assert run_digest(out) == reference[1]


def test_analyze_and_fit_of_an_incomplete_run_say_up_to_which_time(tmp_path, monkeypatch,
                                                                   capsys):
    from heapflow.cli import main

    out = interrupted_run(tmp_path, monkeypatch)
    with h5py.File(out / "run.h5", "r") as f:
        t_last = float(f["fields/t"][-1])
    nc = tmp_path / "fields.nc"
    assert main(["analyze", str(out), "-o", str(nc), "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "the run is not complete" in text and f"up to t = {t_last:.4g} s" in text
    rc = main(["fit", str(nc)])
    res = capsys.readouterr()
    assert rc == 0 and "the run is not complete" in res.out


# --- checkpoints that prove their integrity (issue 28, item 4) ------------------------------

def test_a_flipped_byte_in_the_newest_checkpoint_is_found_and_the_previous_used(
        tmp_path, monkeypatch, reference):
    import struct

    out = interrupted_run(tmp_path, monkeypatch)
    newest = checkpoint_path(out)
    with h5py.File(newest, "r") as f:
        assert float(f["engine/material.friction"][()]) == 0.4
    raw = bytearray(newest.read_bytes())
    at = raw.find(struct.pack("<d", 0.4))
    assert at > 0
    raw[at + 6] ^= 0x30  # 0.4 -> 0.8: one byte of the exponent and mantissa
    assert struct.unpack("<d", bytes(raw[at:at + 8]))[0] == 0.8
    newest.write_bytes(bytes(raw))
    run_heap(pin_config(DURATION), out, progress=False, resume=True)
    log = (out / "log.txt").read_text()
    assert "checksum mismatch" in log and "resumed from the previous checkpoint" in log
    assert run_digest(out) == reference[1]


def test_a_checkpoint_with_other_physics_is_refused_naming_the_key(tmp_path, monkeypatch):
    out = interrupted_run(tmp_path, monkeypatch)
    for path in (checkpoint_path(out), previous_path(checkpoint_path(out))):
        with h5py.File(path, "a") as f:  # another run's checkpoint, consistent in itself
            f["engine/material.friction"][()] = 0.8
            f.attrs["sha256"] = ckmod.content_digest(f.attrs["meta"], f)
    with pytest.raises(DataFileError, match=r"physics is not the config's \(material\."
                                            r"friction: 0.8 in the checkpoint, 0.4 in the "
                                            r"config\).*--overwrite") as e:
        run_heap(pin_config(DURATION), out, progress=False, resume=True)
    assert "\n" not in str(e.value)


def test_two_bad_checkpoints_are_both_named(tmp_path, monkeypatch):
    out = interrupted_run(tmp_path, monkeypatch)
    for path in (checkpoint_path(out), previous_path(checkpoint_path(out))):
        path.write_bytes(path.read_bytes()[:1000])
    with pytest.raises(DataFileError) as e:
        run_heap(pin_config(DURATION), out, progress=False, resume=True)
    msg = str(e.value)
    assert "state.h5: unreadable" in msg and "state.prev.h5: unreadable" in msg
    assert "--overwrite" in msg and "\n" not in msg


def test_a_run_written_with_compressed_appends_is_expanded_on_resume(tmp_path, monkeypatch,
                                                                     reference):
    """A run started before appends were left uncompressed (its run.h5 compressed
    throughout) continues bitwise, with run.h5 rewritten uncompressed first; the finished
    run is compacted again."""
    from heapflow.io.store import RunStoreWriter

    out = interrupted_run(tmp_path, monkeypatch)
    store = RunStoreWriter(out / "run.h5")
    store.truncate(read_checkpoint(checkpoint_path(out))[2]["counters"])
    store.compact()
    assert store.appends_compressed()
    run_heap(pin_config(DURATION), out, progress=False, resume=True)
    assert "rewrote run.h5 with uncompressed appendable datasets" in \
        (out / "log.txt").read_text()
    assert run_digest(out) == reference[1]
    assert store.appends_compressed()  # compacted at the end


def test_a_resume_of_a_run_still_starting_names_its_holder(tmp_path):
    """A run that has taken its folder's lock but not yet written its config (the moment
    a busy machine stretches): a second command is told who holds it, not that there is
    nothing to resume."""
    out = tmp_path / "run"
    out.mkdir()
    code = ("import fcntl, json, os, sys, time; fh = open(sys.argv[1], 'a+'); "
            "fcntl.flock(fh.fileno(), fcntl.LOCK_EX); fh.write(json.dumps({'pid': os.getpid(),"
            " 'host': 'here', 'started': 'now'})); fh.flush(); print('held', flush=True); "
            "time.sleep(120)")
    holder = subprocess.Popen([sys.executable, "-c", code, str(out / ".lock")],
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(ConfigError, match=f"in use by another heapflow run \\(pid "
                                              f"{holder.pid}"):
            run_heap(pin_config(DURATION), out, progress=False, resume=True)
    finally:
        holder.kill()
        holder.wait()
