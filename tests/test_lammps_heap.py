"""The bounded heap on LAMMPS at small scale (a few hundred particles, 0.1 s simulated):
the run directory is the one analysis reads, particles enter at the scheduled rate, the
standalone deck runs with plain ``lmp`` and its dumps are read back, restarts resume.

LAMMPS is required here (CI installs lammps[mpi]): a missing module is a failure.
"""

import math
import os
import shutil
import signal
import subprocess

import numpy as np
import pytest

from heapflow.backends.lammps import (
    LammpsEngine,
    build_scene,
    drive,
    run_lammps,
)
from heapflow.backends.lammps_deck import write_deck
from heapflow.backends.lammps_env import LammpsError, lmp_executable
from heapflow.errors import ConfigError
from heapflow.heap.run import RunInterrupted, resolve_config
from heapflow.io.dump import iter_dump
from heapflow.io.runstore import open_run

SMALL = """
[geometry]
width = 0.04
gap = 0.006
feed_zone_width = 0.015

[feed]
kind = "step"
q1 = "11 cm^2/s"
q2 = "22 cm^2/s"
t_change = 0.0
ramp = 0.01

[contact]
collision_time = 5e-4

[preparation]
method = "packed"
base_height = 0.004
relax_time = 0.01
duration = 0.04
steady_window = 0.04

[sampling]
window = 0.01
interval = 0.005
snapshot_interval = 0.02

[feeder]
drop_height = 0.03

[run]
duration = 0.04
seed = 5
"""


@pytest.fixture(scope="module")
def config(tmp_path_factory):
    path = tmp_path_factory.mktemp("cfg") / "small.toml"
    path.write_text(SMALL)
    return path


@pytest.fixture(scope="module")
def rundir(config, tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "run"
    run_lammps(config, out, progress=False)
    return out


def test_run_directory_follows_the_contract(rundir, config):
    for name in ("config.toml", "run.h5", "log.txt", "checkpoint", "lammps/log.lammps"):
        assert (rundir / name).exists(), name
    scene = build_scene(resolve_config(config))
    with open_run(rundir) as run:
        assert run.width == pytest.approx(0.04) and run.gap == pytest.approx(0.006)
        f = run.read_fields()
        # windows of 0.01 s from the start of the q1 stage (t = -0.04) to t = 0.04
        assert np.allclose(f.t, np.arange(-0.035, 0.04, 0.01))
        assert f.velocity_x.shape == (8, f.x.size, f.z.size)
        assert np.all(np.isfinite(f.surface_height[:, 1:-1]))
        phi = f.packing_fraction
        assert 0.45 < np.nanmax(phi) < 0.74
        snaps = list(run.iter_snapshots())
        last = snaps[-1]
        assert last.time == pytest.approx(0.04)
        assert last.n == scene.n_total
        assert np.array_equal(last.ids, np.arange(1, scene.n_total + 1))
        r = last.radius
        assert r.min() >= 0.9e-3 - 1e-12 and r.max() <= 1.1e-3 + 1e-12
        pos = last.position
        assert np.all(pos[:, 0] > 0) and np.all(pos[:, 0] < 0.04)
        assert np.all(pos[:, 1] > 0) and np.all(pos[:, 1] < 0.006)
        assert np.all(pos[:, 2] > 0)
        assert run.attrs["engine"] == "lammps" and run.attrs["complete"] == 1
    import h5py

    with h5py.File(rundir / "run.h5") as h5:  # the heap's steady-state record before t = 0
        st = dict(h5["steady_state"].attrs)
    assert st["v_expected"] == pytest.approx(11e-4 / 0.04)
    assert np.isfinite(st["v_mean"]) and st["window"] == pytest.approx(0.04)
    assert "steady-state check" in (rundir / "log.txt").read_text()


def test_particles_enter_at_the_scheduled_rate(rundir, config):
    import h5py

    scene = build_scene(resolve_config(config))
    v_max = math.pi / 6 * 2.2e-3**3
    with h5py.File(rundir / "run.h5") as h5:
        t = h5["feed/t"][()]
        target = h5["feed/target_volume"][()]
        inserted = h5["feed/inserted_volume"][()]
        counts = [h5[f"snapshots/{k}"].attrs["step"] for k in sorted(h5["snapshots"])]
        sizes = [h5[f"snapshots/{k}/ids"].shape[0] for k in sorted(h5["snapshots"])]
    # at each sample the particles present lag the target by at most one batch + v/2
    batch_vol = scene.T * 0.58 * 22e-4 * scene.batch * scene.dt
    assert np.all(np.abs(inserted - target) <= batch_vol + 0.5 * v_max)
    # achieved rate over the main stage = q2 T phi_bar
    sel = t >= 0.015
    rate = (inserted[sel][-1] - inserted[sel][0]) / (t[sel][-1] - t[sel][0])
    assert rate == pytest.approx(22e-4 * 0.006 * 0.58, rel=0.1)
    # snapshot sizes = initial heap + the particles scheduled up to their step
    for step, n in zip(counts, sizes, strict=True):
        assert n == scene.n_initial + scene.inserted_upto(step)


def test_analysis_reads_the_lammps_run(rundir):
    from heapflow.analysis.pipeline import analyze_run

    ds = analyze_run(rundir)
    assert "surface_height" in ds and "flux" in ds
    assert ds.sizes["t"] == 8
    h = ds["surface_height"].values
    assert np.nanmax(h) > 0.01


def test_lammps_snapshots_hold_the_contact_list_and_give_the_contact_stress(rundir):
    """The LAMMPS engine's snapshots carry LAMMPS's own contact list (``compute
    pair/local`` normal + tangential, ``property/local`` ids): touching pairs of atoms
    that exist, each once, and the CG contact stress of the heap is compressive."""
    from heapflow.analysis.cg import analyze_run_cg

    with open_run(rundir) as run:
        snap = run.snapshot(-1)
        c = snap.contacts
    assert c is not None and c["ids_a"].size > 100
    assert np.all(c["ids_a"] < c["ids_b"]) and np.isin(c["ids_b"], snap.ids).all()
    keys = c["ids_a"] * 10**6 + c["ids_b"]
    assert np.unique(keys).size == keys.size
    pos = dict(zip(snap.ids.tolist(), snap.position, strict=True))
    rad = dict(zip(snap.ids.tolist(), snap.radius, strict=True))
    gap = [np.linalg.norm(pos[a] - pos[b]) - rad[a] - rad[b]
           for a, b in zip(c["ids_a"].tolist(), c["ids_b"].tolist(), strict=True)]
    assert max(gap) < 1e-9  # touching: pair/local's zero-force neighbours are dropped
    ds = analyze_run_cg(rundir, "gauss", window=None)
    assert np.nanmax(ds["contact_stress_zz"].values) > 0


def test_existing_rundir_is_refused(rundir, config):
    with pytest.raises(ConfigError, match="--resume"):
        run_lammps(config, rundir, progress=False)


def test_interrupted_run_resumes_to_the_same_heap(config, rundir, tmp_path):
    out = tmp_path / "resumed"
    shutil.copytree(rundir, out)  # the same resolved config, then start over in place
    for name in ("run.h5", "checkpoint", "lammps", "log.txt"):
        p = out / name
        shutil.rmtree(p) if p.is_dir() else p.unlink()

    stop = build_scene(resolve_config(config)).s_zero + 200  # just after t = 0

    def interrupt(step, total, natoms, sps, t):
        if step == stop:
            os.kill(os.getpid(), signal.SIGINT)

    with pytest.raises(RunInterrupted):
        drive(out, resume=False, n_classes=5, progress=interrupt)
    with open_run(out) as run:
        assert run.read_fields().t.size == 4  # windows up to t = 0 were written
    run_lammps(config, out, resume=True, progress=False)
    with open_run(out) as a, open_run(rundir) as b:
        fa, fb = a.read_fields(), b.read_fields()
        assert np.allclose(fa.t, fb.t)
        sa, sb = a.snapshot(-1), b.snapshot(-1)
        assert sa.n == sb.n
        # LAMMPS restarts keep the contact history: the trajectory continues unchanged
        assert np.allclose(sa.position, sb.position, rtol=0, atol=1e-9)
        assert np.allclose(fa.packing_fraction, fb.packing_fraction, atol=1e-9,
                           equal_nan=True)
    assert "resumed" in (out / "log.txt").read_text()


@pytest.mark.slow
def test_two_mpi_ranks_give_the_same_heap(tmp_path):
    # a shorter run (MPI ranks spin-wait on a loaded machine): 0.02 s at q1, 0.02 s after
    short = tmp_path / "short.toml"
    short.write_text(SMALL.replace("duration = 0.04", "duration = 0.02")
                     .replace("steady_window = 0.04", "steady_window = 0.02"))
    one, out = tmp_path / "np1", tmp_path / "np2"
    run_lammps(short, one, progress=False)
    run_lammps(short, out, np=2, progress=False)
    with open_run(out) as a, open_run(one) as b:
        assert a.attrs["lammps_ranks"] == 2
        sa, sb = a.snapshot(-1), b.snapshot(-1)
        assert sa.n == sb.n and np.array_equal(sa.radius, sb.radius)
        # the contact list gathered over both ranks: each pair once, as many as on one
        for c in (sa.contacts, sb.contacts):
            assert c is not None and c["ids_a"].size > 50
            keys = c["ids_a"] * 10**6 + c["ids_b"]
            assert np.unique(keys).size == keys.size
        assert abs(sa.contacts["ids_a"].size / sb.contacts["ids_a"].size - 1) < 0.1
        # a different summation order (domain decomposition) lets the flowing particles
        # drift apart chaotically; the heap is the same: most particles within d/4, the
        # surface within one diameter, the same packing
        d = np.linalg.norm(sa.position - sb.position, axis=1)
        assert np.median(d) < 0.5e-3
        fa, fb = a.read_fields(), b.read_fields()
        assert np.nanmax(np.abs(fa.surface_height - fb.surface_height)) < 2e-3
        pa, pb = np.nanmean(fa.packing_fraction), np.nanmean(fb.packing_fraction)
        assert pa == pytest.approx(pb, rel=0.02)


def test_lammps_error_is_one_line_with_the_lammps_message(config, tmp_path):
    scene = build_scene(resolve_config(config))
    run = LammpsEngine(scene, tmp_path, density=2500.0)
    (tmp_path / "lammps").mkdir()
    run.open(append_log=False)
    try:
        with pytest.raises(LammpsError, match="ERROR.*[Uu]nknown command"):
            run.cmd("no_such_command 1 2")
    finally:
        run.close()
    assert "LAMMPS error" in (tmp_path / "log.txt").read_text()


@pytest.fixture(scope="module")
def deck(config, tmp_path_factory):
    out = tmp_path_factory.mktemp("deck") / "deck"
    write_deck(config, out, restart_every=0.02, dump_every=0.01)
    res = subprocess.run([lmp_executable(), "-in", "in.heap", "-log", "log.lammps"],
                         cwd=out, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    assert "heapflow: run complete" in res.stdout
    return out


def test_standalone_deck_runs_and_its_dumps_read_back(deck, config):
    scene = build_scene(resolve_config(config))
    dumps = sorted(deck.glob("dump.*.lammpstrj"))
    n_dump = round(0.01 / scene.dt)
    assert len(dumps) == scene.s_end // n_dump + 1  # every 0.01 s from the start to the end
    for path in dumps:
        for fr in iter_dump(path):
            # LAMMPS dumps at the end of a run's step, before that step's batch enters
            side = "right" if fr.timestep == 0 else "left"
            n_fed = int(np.searchsorted(scene.insert_step, fr.timestep, side=side))
            assert fr.n == scene.n_initial + n_fed
            assert fr.time == pytest.approx(scene.time(fr.timestep), abs=1e-9)
            assert np.all(fr["radius"] > 0.89e-3)
    assert (deck / "restart" / "heap.restart").is_file()


def test_standalone_deck_dumps_feed_the_analysis(deck):
    from heapflow.analysis.pipeline import analyze_run

    ds = analyze_run(deck, source="dumps", window=0.02)
    assert ds.sizes["t"] >= 4
    assert np.nanmax(ds["surface_height"].values) > 0.01


def test_standalone_deck_resumes_from_its_restart(deck, tmp_path):
    part = tmp_path / "part"
    shutil.copytree(deck, part, ignore=shutil.ignore_patterns("dump.*", "restart", "log*"))
    # stop after the first restart file: cut in.feed there
    lines = (part / "in.feed").read_text().splitlines()
    cut = next(i for i, ln in enumerate(lines) if ln.startswith("shell mv")) + 1
    (part / "in.feed").write_text("\n".join(lines[:cut]) + "\n")
    lmp = lmp_executable()
    res = subprocess.run([lmp, "-in", "in.heap", "-log", "none"], cwd=part,
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stdout[-2000:]
    (part / "in.feed").write_text("\n".join(lines) + "\n")
    res = subprocess.run([lmp, "-in", "in.resume", "-log", "none"], cwd=part,
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stdout[-2000:]
    assert "heapflow: run complete" in res.stdout
    a = next(iter_dump(sorted(part.glob("dump.*.lammpstrj"))[-1]))
    b = next(iter_dump(sorted(deck.glob("dump.*.lammpstrj"))[-1]))
    assert a.timestep == b.timestep and a.n == b.n
    assert np.allclose(a.position, b.position, rtol=0, atol=1e-9)


def test_packed_heap_is_the_one_our_engine_builds(config, tmp_path):
    from heapflow.engines.numba import NumbaEngine
    from heapflow.heap.feeding import LiveFeed
    from heapflow.heap.scene import HeapScene

    cfg = resolve_config(config)
    scene = build_scene(cfg)
    rng = np.random.Generator(np.random.PCG64(cfg.run.seed))
    ours = HeapScene(cfg, tmp_path, NumbaEngine, LiveFeed(cfg, rng, scene.H))
    ours.start_new()
    st = ours.engine.gather(("position", "radius"))
    assert st["radius"].size == scene.n_initial > 300
    assert np.array_equal(st["position"], scene.initial_position)
    assert np.array_equal(st["radius"], scene.initial_radius)


def test_fill_from_empty_builds_a_heap(tmp_path):
    text = (SMALL.replace('method = "packed"', 'method = "fill"\nfill_rate = "30 cm^2/s"')
            .replace("base_height = 0.004", "base_height = 0.0")
            .replace("width = 0.04", "width = 0.03").replace('"22 cm^2/s"', '"11 cm^2/s"'))
    cfg = tmp_path / "fill.toml"
    cfg.write_text(text)
    scene = build_scene(resolve_config(cfg))
    assert scene.n_initial == 0 and scene.insertion.n > 200
    # the predicted fill: area W^2 tan(alpha)/2 at 30 cm^2/s, then q1 for 0.04 s
    t_fill = 0.5 * 0.03**2 * math.tan(math.radians(28)) / 30e-4
    assert scene.time(0) == pytest.approx(-(t_fill + 0.04), abs=scene.window_steps * scene.dt)
    out = run_lammps(cfg, tmp_path / "run", progress=False)
    with open_run(out) as run:
        h = run.read_fields().surface_height
        snap = run.snapshot(-1)
    assert snap.n == scene.insertion.n
    assert np.all(np.isfinite(h[-1]))
    assert h[-1][0] > h[-1][-1]  # a heap sloping down from the feed zone


def test_driver_writes_lammps_dumps_beside_run_h5(rundir):
    dumps = sorted((rundir / "lammps").glob("dump.*.lammpstrj"))
    assert dumps
    with open_run(rundir) as run:
        by_step = {run.snapshot(k).step: run.snapshot(k) for k in range(run.n_snapshots)}
    checked = 0
    for path in dumps:
        fr = next(iter_dump(path))
        if fr.timestep in by_step:
            snap = by_step[fr.timestep]
            ids = fr["id"]
            assert np.array_equal(ids, snap.ids[: ids.size])
            assert np.allclose(fr.position, snap.position[: ids.size], rtol=1e-10, atol=0)
            checked += 1
    assert checked >= 2
