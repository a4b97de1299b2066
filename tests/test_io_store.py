"""run.h5 written by the heap (layout of docs/contracts.md), read by heapflow.io.runstore;
truncation on resume; VTK and LAMMPS-dump export."""

import h5py
import numpy as np
import pytest

from heapflow.commands.export import export_run
from heapflow.io.checkpoint import read_checkpoint, write_checkpoint
from heapflow.io.dump import read_dump
from heapflow.io.runstore import open_run
from heapflow.io.store import RunStoreWriter
from heapflow.io.vtk import read_vtp_points


def particles(n, seed, frozen=False):
    rng = np.random.default_rng(seed)
    return {
        "ids": np.arange(n, dtype=np.int64) + 100 * seed,
        "radius": rng.uniform(9e-4, 1.1e-3, n), "position": rng.random((n, 3)) * 0.01,
        "velocity": rng.normal(size=(n, 3)), "angular_velocity": rng.normal(size=(n, 3)),
        "frozen": np.full(n, frozen, np.uint8),
    }


def make_store(path):
    w = RunStoreWriter(path)
    xs, x, z = np.arange(4) * 0.005, np.arange(2) * 0.01, np.arange(3) * 0.002
    w.create({"width": 0.02, "gap": 0.012, "phi_bar": 0.58, "t_change": 0.0, "height": 0.1},
             xs, x, z, window=0.05, interval=0.005)
    return w


def rows(k, t0):
    return {"t": np.arange(k) * 0.05 + t0, "surface_height": np.full((k, 4), 0.01),
            "velocity_x": np.ones((k, 2, 3)), "packing_fraction": np.full((k, 2, 3), 0.5)}


def test_layout_is_read_by_the_measurement_side(tmp_path):
    w = make_store(tmp_path / "run.h5")
    w.append(fields=rows(3, 0.025))
    w.write_snapshot(0, 0.0, 10, particles(5, 1))
    st = particles(2, 2, frozen=True)
    st["time_removed"] = np.array([0.05, 0.05])
    w.append(static=st)
    w.write_snapshot(1, 0.1, 20, particles(4, 3))
    with open_run(tmp_path) as run:
        assert run.width == 0.02 and run.phi_bar == 0.58
        f = run.read_fields()
        assert f.surface_height.shape == (3, 4) and f.velocity_x.shape == (3, 2, 3)
        assert f.window == 0.05
        s0 = run.snapshot(0)  # before the removal: no static particles
        assert s0.n == 5 and not s0.static.any()
        s1 = run.snapshot(1)
        assert s1.n == 6 and s1.static.sum() == 2 and s1.frozen[s1.static].all()
        assert s1.time == pytest.approx(0.1) and s1.step == 20


def test_truncate_drops_what_came_after_the_checkpoint(tmp_path):
    w = make_store(tmp_path / "run.h5")
    w.append(fields=rows(2, 0.0), feed={"t": np.zeros(3), "target_volume": np.zeros(3),
                                         "inserted_volume": np.zeros(3),
                                         "count": np.zeros(3, np.int64)})
    w.write_snapshot(0, 0.0, 0, particles(3, 1))
    c = w.counters()
    assert c == {"fields": 2, "static": 0, "feed": 3, "snapshots": 1}
    w.append(fields=rows(5, 1.0))
    w.write_snapshot(1, 1.0, 5, particles(3, 2))
    w.truncate(c)
    assert w.counters() == c
    with h5py.File(tmp_path / "run.h5") as f:
        assert list(f["snapshots"]) == ["000000"]
        assert f["fields/t"].shape == (2,)
        assert f["fields/velocity_x"].chunks is not None  # chunked
        # appended rows are not compressed while the run goes on (a kill during an append
        # cannot damage the rows before it), snapshots are
        assert f["fields/velocity_x"].compression is None
        assert f["snapshots/000000/position"].compression == "gzip"


def test_compact_compresses_every_dataset_with_the_same_content_and_expand_undoes_it(
        tmp_path):
    w = make_store(tmp_path / "run.h5")
    w.append(fields=rows(4, 0.0), feed={"t": np.arange(3.0), "target_volume": np.ones(3),
                                         "inserted_volume": np.ones(3),
                                         "count": np.arange(3, dtype=np.int64)})
    w.write_snapshot(0, 0.0, 0, particles(3, 1))

    def content():
        out = {}
        with h5py.File(tmp_path / "run.h5") as f:
            f.visititems(lambda n, o: out.__setitem__(n, o[()].tobytes())
                         if isinstance(o, h5py.Dataset) else None)
            comp = {n: f[n].compression for n in ("fields/t", "feed/count", "static/ids")}
        return out, comp

    before, comp = content()
    assert set(comp.values()) == {None}
    w.compact()
    after, comp = content()
    assert after == before and set(comp.values()) == {"gzip"}
    assert w.counters() == {"fields": 4, "static": 0, "feed": 3, "snapshots": 1}
    w.expand()
    again, comp = content()
    assert again == before and set(comp.values()) == {None}


def test_checkpoint_round_trip_and_atomicity(tmp_path):
    p = tmp_path / "checkpoint" / "state.h5"
    eng = {"position": np.random.default_rng(0).random((50, 3)), "step": np.array(7),
           "wall_name": np.array([b"left", b"bottom"], dtype="S64")}
    write_checkpoint(p, eng, {"vol_sum": np.ones((2, 2))}, {"step": 7, "rng": {"s": 2**100}})
    e, h, m = read_checkpoint(p)
    assert np.array_equal(e["position"], eng["position"]) and int(e["step"]) == 7
    assert m["rng"]["s"] == 2**100
    # a failing write leaves the previous checkpoint intact
    with pytest.raises(TypeError):
        write_checkpoint(p, {"bad": np.array([object()])}, {}, {"step": 8})
    assert read_checkpoint(p)[2]["step"] == 7
    assert sorted(x.name for x in p.parent.iterdir()) == ["state.h5"]


def test_export_vtk_and_lammps_dump(tmp_path):
    w = make_store(tmp_path / "run.h5")
    w.write_snapshot(0, 0.0, 10, particles(5, 1))
    w.write_snapshot(1, 0.1, 20, particles(4, 3))
    st = particles(2, 2, frozen=True)
    st["time_removed"] = np.array([0.05, 0.05])
    w.append(static=st)
    pvd = export_run(tmp_path, "vtk")
    assert pvd.name == "run.pvd" and 'timestep="0.1"' in pvd.read_text()
    pos, data = read_vtp_points(tmp_path / "export" / "snapshot_000001.vtp")
    assert pos.shape == (6, 3) and sorted(data["type"].tolist()) == [1, 1, 1, 1, 3, 3]
    with open_run(tmp_path) as run:
        s = run.snapshot(1)
    assert np.array_equal(pos, s.position) and np.array_equal(data["radius"], s.radius)
    dump = export_run(tmp_path, "lammps-dump")
    frames = read_dump(dump)
    assert len(frames) == 2 and frames[1].n == 6 and frames[1].time == pytest.approx(0.1)
    assert np.array_equal(frames[1].position, s.position)
    assert sorted(frames[1]["type"].tolist()) == [1, 1, 1, 1, 3, 3]


def test_branch_readers_share_a_run_directory_lock_that_a_writer_excludes(tmp_path):
    """Sibling branches copy the same source at once (shared locks); no run writes the
    folder while one reads, and no reader enters while a run writes; a reader leaves the
    writer's record alone."""
    import json

    from heapflow.errors import ConfigError
    from heapflow.io.lock import LOCK_NAME, RunLock

    src = tmp_path / "src"
    with RunLock(src):
        record = json.loads((src / LOCK_NAME).read_text())
        with pytest.raises(ConfigError, match=f"pid {record['pid']}"):
            RunLock(src, shared=True).acquire()
    a, b = RunLock(src, shared=True).acquire(), RunLock(src, shared=True).acquire()
    try:
        with pytest.raises(ConfigError, match="in use by another heapflow run"):
            RunLock(src).acquire()
        assert (src / LOCK_NAME).read_text() == ""  # the writer's record was cleared
    finally:
        a.release()
        b.release()
    with RunLock(src) as lock:  # free again once the readers are gone
        assert lock.note is None
