"""run.h5 read side: contract checks and one-line errors naming the file and the gap."""

import h5py
import numpy as np
import pytest

from heapflow.errors import DataFileError
from heapflow.io.runstore import open_run, read_run_config


def _write(path, fields=True, snapshots=True, static=True, fmt="heapflow-run", version=1):
    with h5py.File(path, "w") as f:
        f.attrs.update(format=fmt, version=version, width=0.2, gap=0.012, phi_bar=0.58,
                       t_change=0.0)
        if snapshots:
            g = f.create_group("snapshots")
            # written out of order on purpose: the reader sorts by time
            for name, t, n in (("000001", 0.5, 3), ("000000", 0.1, 2)):
                s = g.create_group(name)
                s.attrs.update(time=t, step=int(t * 1000))
                s["ids"] = np.arange(n, dtype=np.int64) + (10 if t > 0.2 else 0)
                s["radius"] = np.full(n, 1e-3)
                s["position"] = np.full((n, 3), t)
                s["velocity"] = np.ones((n, 3))
                s["angular_velocity"] = np.zeros((n, 3))
                s["frozen"] = np.zeros(n, np.uint8)
        if static:
            st = f.create_group("static")
            st["ids"] = np.array([100, 101], dtype=np.int64)
            st["radius"] = np.full(2, 1e-3)
            st["position"] = np.zeros((2, 3))
            st["velocity"] = np.zeros((2, 3))
            st["angular_velocity"] = np.zeros((2, 3))
            st["frozen"] = np.ones(2, np.uint8)
            st["time_removed"] = np.array([0.05, 0.3])
        if fields:
            g = f.create_group("fields")
            g.attrs["window"] = 0.05
            g["t"] = np.array([0.0, 0.05])
            g["x_surface"] = np.arange(4) * 0.005 + 0.0025
            g["surface_height"] = np.ones((2, 4))
            g["x"] = np.array([0.005, 0.015])
            g["z"] = np.array([0.001, 0.003, 0.005])
            g["velocity_x"] = np.zeros((2, 2, 3))
            g["packing_fraction"] = np.zeros((2, 2, 3))
    return path


def test_reads_attrs_snapshots_in_time_order_and_static(tmp_path):
    _write(tmp_path / "run.h5")
    with open_run(tmp_path) as run:
        assert (run.width, run.gap, run.phi_bar, run.t_change) == (0.2, 0.012, 0.58, 0.0)
        assert run.snapshot_keys() == ["000000", "000001"]
        np.testing.assert_allclose(run.snapshot_times(), [0.1, 0.5])
        snaps = list(run.iter_snapshots())
        # at t = 0.1 only the particle removed at 0.05 is static; at 0.5 both are
        assert [s.n for s in snaps] == [3, 5]
        assert snaps[0].static.tolist() == [False, False, True]
        assert snaps[1].ids.tolist() == [10, 11, 12, 100, 101]
        assert run.snapshot(1, include_static=False).n == 3
        f = run.read_fields()
        assert f.window == 0.05 and f.velocity_x.shape == (2, 2, 3)


def test_missing_file_and_not_hdf5(tmp_path):
    with pytest.raises(DataFileError, match="run file not found"):
        open_run(tmp_path)
    (tmp_path / "run.h5").write_bytes(b"not an hdf5 file at all" * 10)
    with pytest.raises(DataFileError, match=r"run.h5: not a readable HDF5 file"):
        open_run(tmp_path)


def test_truncated_file(tmp_path):
    p = _write(tmp_path / "run.h5")
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])
    with pytest.raises(DataFileError) as exc:
        with open_run(p) as run:
            list(run.iter_snapshots())
            run.read_fields()
    assert str(p) in str(exc.value) and "\n" not in str(exc.value)


@pytest.mark.parametrize("kw, match", [
    ({"fmt": "other"}, "format is 'other'"),
    ({"version": 7}, "unsupported version 7"),
    ({"fields": False, "snapshots": False}, "no /fields and no /snapshots"),
])
def test_contract_violations(tmp_path, kw, match):
    _write(tmp_path / "run.h5", **kw)
    with pytest.raises(DataFileError, match=match):
        open_run(tmp_path)


def test_missing_dataset_and_bad_shape(tmp_path):
    p = _write(tmp_path / "run.h5")
    with h5py.File(p, "a") as f:
        del f["fields/packing_fraction"]
        del f["snapshots/000000/radius"]
        f["static/ids"][...] = f["static/ids"][...]
    with open_run(p) as run:
        with pytest.raises(DataFileError, match="/fields: missing dataset.s. packing_fraction"):
            run.read_fields()
        with pytest.raises(DataFileError, match="/snapshots/000000: missing dataset 'radius'"):
            run.snapshot(0)
    with h5py.File(p, "a") as f:
        f["fields/packing_fraction"] = np.zeros((2, 2, 2))
    with open_run(p) as run:
        with pytest.raises(DataFileError, match=r"packing_fraction: shape \(2, 2, 2\)"):
            run.read_fields()


def test_missing_attribute(tmp_path):
    p = _write(tmp_path / "run.h5")
    with h5py.File(p, "a") as f:
        del f.attrs["gap"]
    with pytest.raises(DataFileError, match="missing file attribute.s. gap"):
        open_run(p)


def test_config_toml(tmp_path):
    assert read_run_config(tmp_path) == {}
    (tmp_path / "config.toml").write_text("[feed]\nq1 = 1\n")
    assert read_run_config(tmp_path) == {"feed": {"q1": 1}}
    (tmp_path / "config.toml").write_text("[feed\n")
    with pytest.raises(DataFileError, match="config.toml: not valid TOML"):
        read_run_config(tmp_path)


def test_fields_times_must_increase(tmp_path):
    p = _write(tmp_path / "run.h5")
    with h5py.File(p, "a") as f:
        f["fields/t"][...] = [0.05, 0.05]
    with open_run(p) as run:
        with pytest.raises(DataFileError, match="/fields/t: times must be finite and strictly"):
            run.read_fields()


def test_reads_what_the_heap_run_writes(tmp_path):
    """The contract from both sides: heapflow.io.store writes, heapflow.io.runstore
    reads."""
    from heapflow.io.store import RunStoreWriter

    xs, x, z = np.arange(4) * 0.005 + 0.0025, np.array([0.005, 0.015]), np.array([0.001])
    w = RunStoreWriter(tmp_path / "run.h5")
    w.create({"width": 0.02, "gap": 0.012, "phi_bar": 0.58, "t_change": 0.0, "q1": 1e-3},
             xs, x, z, window=0.05, interval=0.005)
    w.append(fields={"t": [0.0, 0.05], "surface_height": np.ones((2, 4)),
                     "velocity_x": np.zeros((2, 2, 1)), "packing_fraction": np.ones((2, 2, 1))},
             static={"ids": [7], "radius": [1e-3], "position": [[0.01, 0.006, 0.001]],
                     "velocity": [[0, 0, 0]], "angular_velocity": [[0, 0, 0]], "frozen": [1],
                     "time_removed": [0.02]})
    w.write_snapshot(0, 0.04, 40, {"ids": np.array([1, 2]), "radius": np.full(2, 1e-3),
                                   "position": np.zeros((2, 3)), "velocity": np.ones((2, 3)),
                                   "angular_velocity": np.zeros((2, 3)),
                                   "frozen": np.zeros(2)})
    with open_run(tmp_path) as run:
        assert run.width == 0.02 and run.attrs["q1"] == 1e-3
        f = run.read_fields()
        assert f.t.tolist() == [0.0, 0.05] and f.window == 0.05
        s = run.snapshot(0)
        assert s.time == 0.04 and s.ids.tolist() == [1, 2, 7] and s.static.tolist()[-1]
