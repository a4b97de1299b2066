"""Whole heap runs at tiny scale: the run directory and run.h5 contract, the feed volume in a
real run, the steady-state check, SIGKILL + resume bitwise identical, static-bed skipping.

The scenes are tiny (W = 4-6 cm) with softer contacts (t_c = 4e-4 s, dt = t_c/40 = 1e-5 s)
so the whole module stays within a couple of minutes on two cores.
"""

import json
import math
import os
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest
import tomli_w

from conftest import tiny_heap_config
from heapflow.heap import run_heap
from heapflow.io.checkpoint import checkpoint_path, read_checkpoint
from heapflow.io.runstore import open_run

V_MAX = math.pi / 6 * 2.2e-3**3


# aggressive skipping, so that freezing and /static are exercised at this scale
SKIP = {"freeze_depth": 0.008, "remove_depth": 0.016, "interval": 0.005, "rest_speed": 0.01}


def tiny(**over):
    return tiny_heap_config(static_bed={**SKIP, **over.pop("static_bed", {})}, **over)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("heap") / "run"
    run_heap(tiny(), out, progress=False)
    return out


def test_run_directory_follows_the_contract(tiny_run):
    assert {p.name for p in tiny_run.iterdir()} >= {"config.toml", "run.h5", "log.txt",
                                                    "checkpoint"}
    assert checkpoint_path(tiny_run).is_file()
    with open_run(tiny_run) as run:
        assert run.width == pytest.approx(0.04) and run.gap == pytest.approx(0.012)
        assert run.phi_bar == pytest.approx(0.58) and run.t_change == 0.0
        f = run.read_fields()
        # windows of 0.02 s from t = -0.08 to 0.04, stamped at their centres
        assert np.allclose(f.t, np.arange(-0.07, 0.04, 0.02), atol=1e-9)
        assert f.x.size == 4 and f.x_surface.size == 8 and np.allclose(np.diff(f.z), 0.002)
        assert np.all(np.isfinite(f.surface_height))
        times = run.snapshot_times()
        assert np.allclose(times, [-0.08, -0.04, 0.0, 0.04], atol=1e-9)
        last = run.snapshot(-1)
        H = run.attrs["height"]
        r = last.radius
        p = last.position
        assert np.all(p[:, 0] >= r * 0.9) and np.all(p[:, 0] <= 0.04 - 0.9 * r)
        assert np.all(p[:, 1] >= r * 0.9) and np.all(p[:, 1] <= 0.012 - 0.9 * r)
        assert np.all(p[:, 2] >= 0.9 * r) and np.all(p[:, 2] <= H)
        assert np.unique(last.ids).size == last.ids.size  # snapshot + /static: each once
        assert last.static.any() and last.frozen.any()  # the static bed was skipped
        assert run.attrs["complete"] == 1


def test_feed_volume_in_a_real_run_stays_within_one_particle(tiny_run):
    with h5py.File(tiny_run / "run.h5") as f:
        t = f["feed/t"][()]
        deficit = f["feed/target_volume"][()] - f["feed/inserted_volume"][()]
        assert int(f.attrs["failed_insertions"]) == 0
        assert t[0] > -0.08 and t[-1] == pytest.approx(0.04)
    assert np.all(np.abs(deficit) <= V_MAX)
    # and the target itself is T phi_bar times the integral of q from t = -0.08 s
    from heapflow.feed import step_feed

    with h5py.File(tiny_run / "run.h5") as f:
        tv = f["feed/target_volume"][()]
    q = step_feed(11e-4, 35e-4, 0.0, 0.02)
    assert np.allclose(tv, 0.012 * 0.58 * q.volume(-0.08, t), rtol=1e-12, atol=1e-18)


def test_resume_of_a_complete_run_does_nothing(tiny_run):
    before = (tiny_run / "run.h5").stat().st_mtime_ns
    run_heap(tiny(), tiny_run, progress=False, resume=True)
    assert (tiny_run / "run.h5").stat().st_mtime_ns == before
    assert "already complete" in (tiny_run / "log.txt").read_text()


def test_resume_with_a_different_config_is_refused(tiny_run):
    from heapflow.errors import ConfigError

    with pytest.raises(ConfigError, match="differs .* at contact.friction"):
        run_heap(tiny(contact={"friction": 0.5}), tiny_run, progress=False, resume=True)


@pytest.mark.slow
def test_a_finished_run_continues_to_a_longer_duration(tmp_path):
    """resume with a longer run.duration extends a complete run (in the same box); the
    sampled fields and the feed record are those of a run made that long in one go."""
    from heapflow.config import read_toml
    from heapflow.errors import ConfigError

    out = tmp_path / "short"
    run_heap(tiny(run={"duration": 0.02}), out, progress=False)
    box = read_toml(out / "config.toml")["geometry"]["height"]
    ref = tmp_path / "one_go"
    run_heap(tiny(geometry={"height": box}), ref, progress=False)
    with pytest.raises(ConfigError, match="run.duration = 0.01 s is shorter than the "
                                          "run's 0.02 s; a resume can only make a run longer"):
        run_heap(tiny(run={"duration": 0.01}), out, progress=False, resume=True)
    run_heap(tiny(), out, progress=False, resume=True)
    assert "extending the run" in (out / "log.txt").read_text()
    with h5py.File(out / "run.h5") as a, h5py.File(ref / "run.h5") as b:
        assert a.attrs["complete"] == 1
        for name in ("fields/t", "fields/surface_height", "fields/velocity_x",
                     "fields/packing_fraction", "feed/inserted_volume", "feed/count"):
            np.testing.assert_array_equal(a[name][()], b[name][()], err_msg=name)
        # the same final particles (the short run's end adds one snapshot at t = 0.02 s)
        ka, kb = sorted(a["snapshots"])[-1], sorted(b["snapshots"])[-1]
        np.testing.assert_array_equal(a[f"snapshots/{ka}/position"][()],
                                      b[f"snapshots/{kb}/position"][()])
    with open_run(out) as run:
        assert json.loads(run.attrs["config"])["run"]["duration"] == 0.04


#: Root attributes that record how and when a file was made, not what it holds.
MAKING = {"provenance", "finished"}


def _h5_items(path):
    out = {}
    with h5py.File(path) as f:
        for k, v in f.attrs.items():
            if k not in MAKING:
                out["@" + k] = v
        def visit(name, obj):
            for k, v in obj.attrs.items():
                if k in ("DIMENSION_LIST", "REFERENCE_LIST"):  # HDF5 object references
                    v = str([list(d.keys()) for d in obj.dims]) if k == "DIMENSION_LIST" else k
                out[f"{name}@{k}"] = v
            if isinstance(obj, h5py.Dataset):
                out[name] = obj[()]
        f.visititems(visit)
    return out


@pytest.mark.slow
def test_sigkill_then_resume_is_bitwise_identical(tmp_path):
    # long enough after the first q1 checkpoint that the kill always lands before the end,
    # however fast the machine
    cfg = tiny(run={"duration": 0.12, "checkpoint_interval": 0.5},
               preparation={"duration": 0.05, "steady_window": 0.04})
    conf = tmp_path / "c.toml"
    conf.write_bytes(tomli_w.dumps(cfg).encode())
    killed = tmp_path / "killed"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "heapflow.cli", "simulate", str(conf), "-o", str(killed),
         "--quiet"], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    ck = checkpoint_path(killed)
    step_at_kill = None
    deadline = time.monotonic() + 240
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.2)
            try:
                meta = read_checkpoint(ck)[2]
            except Exception:
                continue
            if meta["stage"] == "q1" and meta["step"] > 0:
                time.sleep(0.3)  # let it get past the checkpoint before the kill
                step_at_kill = meta["step"]
                break
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    assert step_at_kill is not None, proc.stderr.read().decode()[-2000:]
    assert proc.returncode == -signal.SIGKILL
    meta = read_checkpoint(ck)[2]
    assert not meta["complete"] and meta["step"] >= step_at_kill  # killed mid-run
    run_heap(conf, killed, progress=False, resume=True)
    log = (killed / "log.txt").read_text()
    assert "resumed from the checkpoint" in log
    ref = tmp_path / "ref"
    run_heap(conf, ref, progress=False)
    a, b = _h5_items(killed / "run.h5"), _h5_items(ref / "run.h5")
    assert sorted(a) == sorted(b)
    for k in a:
        x, y = np.asarray(a[k]), np.asarray(b[k])
        assert x.dtype == y.dtype and x.shape == y.shape, k
        if x.dtype.kind == "f":  # bitwise: same bytes (NaN where NaN)
            assert x.tobytes() == y.tobytes(), k
        else:
            assert np.array_equal(x, y), k
    # the final engine state too, particle by particle (rows may be sorted differently)
    ea, _, ma = read_checkpoint(checkpoint_path(killed))
    eb, _, mb = read_checkpoint(checkpoint_path(ref))
    oa, ob = np.argsort(ea["ids"]), np.argsort(eb["ids"])
    n = oa.size
    assert sorted(ea) == sorted(eb)
    for k in eb:
        x, y = np.asarray(ea[k]), np.asarray(eb[k])
        if x.ndim and x.shape[0] == n and k != "wall_name":
            x, y = x[oa], y[ob]
        if k.startswith("contact_"):
            continue
        assert x.tobytes() == y.tobytes(), k
    ka = np.lexsort(np.asarray(ea["contact_ids"]).T[::-1])
    kb = np.lexsort(np.asarray(eb["contact_ids"]).T[::-1])
    for k in ("contact_ids", "contact_history"):
        assert np.asarray(ea[k])[ka].tobytes() == np.asarray(eb[k])[kb].tobytes(), k
    assert ma["rng"] == mb["rng"] and ma["feeder"] == mb["feeder"]


def test_sigterm_writes_a_checkpoint_and_says_how_to_resume(tmp_path):
    conf = tmp_path / "c.toml"
    conf.write_bytes(tomli_w.dumps(tiny()).encode())
    out = tmp_path / "run"
    proc = subprocess.Popen(  # with the progress bar (not --quiet)
        [sys.executable, "-m", "heapflow.cli", "simulate", str(conf), "-o", str(out)],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not (out / "log.txt").is_file():
        time.sleep(0.1)
    while time.monotonic() < deadline and "q1 stage" not in (out / "log.txt").read_text():
        time.sleep(0.1)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130  # interrupted, checkpoint written (heapflow --help)
    assert "SIGTERM" in err.decode() and "--resume" in err.decode()
    meta = read_checkpoint(checkpoint_path(out))[2]
    assert meta["stage"] in ("q1", "main") and not meta["complete"]
    assert json.loads(json.dumps(meta)) == meta


def _h_and_q(rundir):
    with open_run(rundir) as run:
        f = run.read_fields()
    u = np.nan_to_num(f.velocity_x)
    q = (u * f.packing_fraction).sum(axis=2) * (f.z[1] - f.z[0]) / 0.58
    return f.surface_height, q


@pytest.mark.slow
def test_static_bed_skipping_agrees_within_the_seed_to_seed_spread(tmp_path):
    """h(x,t) and q(x,t) with skipping vs without: a skipping run is no farther from a full
    run than two full runs (or two skipping runs) with different seeds are from each other.

    A 15 mm deep bed under the tiny heap gives it a static part to skip, once the built
    packing has finished compacting (relax_time); freezing a bed that still compacts, or
    too shallow or too fast a bed (8 mm, 1 cm/s), fails this test."""
    seeds = (11, 12, 13)
    res = {}
    for skip in (True, False):
        for s in seeds:
            out = tmp_path / f"{int(skip)}_{s}"
            sb = {"enabled": skip, "freeze_depth": 0.012, "remove_depth": 0.017,
                  "rest_speed": 0.001}
            run_heap(tiny(run={"seed": s, "duration": 0.03}, static_bed=sb,
                          preparation={"duration": 0.05, "steady_window": 0.04,
                                       "base_height": 0.015, "relax_time": 0.05}), out,
                     progress=False)
            res[skip, s] = _h_and_q(out)
            with h5py.File(out / "run.h5") as f:
                if skip:
                    assert f["static/ids"].shape[0] > 0
                else:
                    assert f["static/ids"].shape[0] == 0

    def rms(a, b):
        return float(np.sqrt(np.nanmean((a - b) ** 2)))

    for i, name in enumerate(("h", "q")):
        same = [rms(res[m, a][i], res[m, b][i]) for m in (True, False)
                for a in seeds for b in seeds if a < b]
        cross = [rms(res[True, a][i], res[False, b][i]) for a in seeds for b in seeds
                 if a != b]
        assert np.mean(cross) <= 1.2 * np.mean(same), (name, cross, same)


@pytest.mark.slow
def test_fill_from_empty_reaches_the_endwall_then_feeds_q1(tmp_path):
    out = tmp_path / "fill"
    cfg = tiny(preparation={"method": "fill", "fill_rate": 35e-4, "base_height": 0.003,
                            "duration": 0.04, "steady_window": 0.02},
               run={"duration": 0.02})
    run_heap(cfg, out, progress=False)
    log = (out / "log.txt").read_text()
    assert "filling an empty box" in log and "reached the endwall" in log
    with open_run(out) as run:
        f = run.read_fields()
        assert np.all(f.surface_height[0] >= 0.003 - 1e-3)  # the heap spans the width
        assert f.t[0] == pytest.approx(-0.03)
        with h5py.File(out / "run.h5") as h:
            t = h["feed/t"][()]
            dv = h["feed/target_volume"][()] - h["feed/inserted_volume"][()]
        assert np.all(np.abs(dv) <= V_MAX) and t[0] > -0.04


def test_a_key_newer_than_the_stored_config_is_no_change_at_its_default():
    """A run made before a key existed resumes under code that has it, when the key holds
    its default (what the code did before); set off its default, it is a change."""
    from heapflow.config import to_toml_dict
    from heapflow.heap.config import HeapRunConfig
    from heapflow.heap.run import resume_differences

    new = to_toml_dict(HeapRunConfig())
    old = {k: dict(v) if isinstance(v, dict) else v for k, v in new.items()}
    del old["sampling"]["contacts"]  # written before sampling.contacts existed
    assert resume_differences(old, new) == []
    new["sampling"]["contacts"] = False
    assert resume_differences(old, new) == ["sampling.contacts"]
    old["sampling"]["dx"] = 0.02  # an old key that differs is a change as before
    assert "sampling.dx" in resume_differences(old, new)
