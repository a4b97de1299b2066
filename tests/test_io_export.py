"""``heapflow export``: the files are opened by the real readers.

LAMMPS ``read_dump`` (the ``lammps`` module), OVITO (PyPI ``ovito``), VTK's XML PolyData
reader (PyPI ``vtk``, ParaView's reader) and ``gsd.hoomd``. The optional readers come with
``pip install 'heapflow[test-readers]'``; without them their tests are skipped.
"""

import json

import numpy as np
import pytest

from heapflow.cli import main
from heapflow.io.dump import read_dump, write_dump
from heapflow.io.runstore import open_run
from heapflow.io.store import RunStoreWriter
from heapflow.io.vtk import read_vtp_points
from heapflow.workflows import export_run

W, T, H = 0.02, 0.012, 0.1
BOX = np.array([[0.0, W], [0.0, T], [0.0, H]])
READERS = "pip install 'heapflow[test-readers]'"


def _particles(ids, seed, frozen=False):
    rng = np.random.default_rng(seed)
    n = len(ids)
    lo, hi = BOX[:, 0] + 1e-3, BOX[:, 1] - 1e-3
    return {
        "ids": np.asarray(ids, np.int64), "radius": rng.uniform(9e-4, 1.1e-3, n),
        "position": lo + rng.random((n, 3)) * (hi - lo), "velocity": rng.normal(size=(n, 3)),
        "angular_velocity": rng.normal(size=(n, 3)), "frozen": np.full(n, frozen, np.uint8),
    }


def make_run(rundir, first_id=0):
    """A run.h5 with two snapshots and a static record; ids from ``first_id`` (0: our
    engine, 1: LAMMPS). The first snapshot holds a frozen particle."""
    rundir.mkdir(parents=True, exist_ok=True)
    w = RunStoreWriter(rundir / "run.h5")
    w.create({"width": W, "gap": T, "phi_bar": 0.58, "t_change": 0.0, "height": H},
             np.arange(4) * 0.005, np.arange(2) * 0.01, np.arange(3) * 0.002,
             window=0.05, interval=0.005)
    a = _particles(first_id + np.arange(5), 1)
    a["frozen"][2] = 1
    w.write_snapshot(0, 0.0, 10, a)
    w.write_snapshot(1, 0.1, 20, _particles(first_id + np.arange(2, 7), 3))
    st = _particles(first_id + np.arange(2), 2, frozen=True)
    st["time_removed"] = np.array([0.05, 0.05])
    w.append(static=st)
    return rundir


@pytest.fixture()
def run0(tmp_path):
    return make_run(tmp_path / "run")


def _stored(rundir, k):
    with open_run(rundir) as run:
        return run.snapshot(k)


def _by_id(ids, *arrays):
    order = np.argsort(ids)
    return [np.asarray(a)[order] for a in arrays]


# --- LAMMPS dump ----------------------------------------------------------------------


def test_dump_has_fixed_bounds_and_ids_from_one(run0):
    path = export_run(run0, "lammps-dump")
    text = path.read_text()
    assert text.count("ITEM: BOX BOUNDS ff ff ff\n") == 2 and " pp" not in text
    frames = read_dump(path)
    s0, s1 = _stored(run0, 0), _stored(run0, 1)
    assert s0.ids.min() == 0
    assert np.array_equal(frames[0]["id"], s0.ids + 1)
    assert np.array_equal(frames[1]["id"], s1.ids + 1) and frames[1]["id"].min() >= 1
    assert np.array_equal(frames[1].position, s1.position)
    # types: 1 free, 2 frozen, 3 static
    assert frames[0]["type"].tolist() == [1, 1, 2, 1, 1]
    assert sorted(frames[1]["type"].tolist()) == [1] * 5 + [3, 3]
    note = json.loads((path.parent / "run.dump.json").read_text())
    assert note["id_offset"] == 1 and "id + 1" in note["ids"]
    assert note["provenance"]["heapflow_version"]


def test_dump_keeps_ids_that_already_start_at_one(tmp_path):
    rundir = make_run(tmp_path / "lmp", first_id=1)
    frames = read_dump(export_run(rundir, "lammps-dump"))
    assert np.array_equal(frames[1]["id"], _stored(rundir, 1).ids)
    assert json.loads((rundir / "export" / "run.dump.json").read_text())["id_offset"] == 0


def test_write_dump_refuses_bad_boundary_flags(tmp_path):
    fr = {"timestep": 0, "box": BOX, "id": [1], "x": [0.0], "y": [0.0], "z": [0.0],
          "vx": [0.0], "vy": [0.0], "vz": [0.0], "radius": [1e-3]}
    with pytest.raises(ValueError, match="boundary"):
        write_dump(tmp_path / "a.dump", [fr], boundary="ff ff")
    p = write_dump(tmp_path / "b.dump", [fr], boundary="pp ff ff")
    assert "ITEM: BOX BOUNDS pp ff ff" in p.read_text()


def test_lammps_read_dump_accepts_the_export(run0):
    from heapflow.backends.lammps_env import new_lammps

    path = export_run(run0, "lammps-dump")
    s1 = _stored(run0, 1)
    lmp = new_lammps()
    try:
        lmp.commands_string(f"""
            units si
            atom_style sphere
            atom_modify map array
            boundary f f f
            region box block 0 {W} 0 {T} 0 {H}
            create_box 3 box
        """)
        lmp.command(f"read_dump {path} 20 x y z vx vy vz type box yes add keep")
        n = int(lmp.get_natoms())
        ids = np.ctypeslib.as_array(lmp.gather_atoms("id", 0, 1)).copy()
        x = np.ctypeslib.as_array(lmp.gather_atoms("x", 1, 3)).reshape(-1, 3).copy()
        v = np.ctypeslib.as_array(lmp.gather_atoms("v", 1, 3)).reshape(-1, 3).copy()
        typ = np.ctypeslib.as_array(lmp.gather_atoms("type", 0, 1)).copy()
        periodic = lmp.extract_box()[5]
    finally:
        lmp.close()
    assert n == s1.n and list(periodic) == [0, 0, 0]
    want_ids, want_x, want_v = _by_id(s1.ids + 1, s1.ids + 1, s1.position, s1.velocity)
    got_ids, got_x, got_v, got_t = _by_id(ids, ids, x, v, typ)
    assert np.array_equal(got_ids, want_ids)
    np.testing.assert_allclose(got_x, want_x, rtol=0, atol=1e-15)
    np.testing.assert_allclose(got_v, want_v, rtol=1e-15)
    assert sorted(got_t.tolist()) == [1] * 5 + [3, 3]


# --- OVITO ----------------------------------------------------------------------------


def _ovito():
    return pytest.importorskip("ovito.io", reason=f"OVITO not installed ({READERS})")


def test_ovito_reads_the_dump_as_non_periodic_particles(run0):
    io = _ovito()
    path = export_run(run0, "lammps-dump")
    pipe = io.import_file(str(path))
    assert pipe.num_frames == 2
    data = pipe.compute(1)
    s1 = _stored(run0, 1)
    assert tuple(bool(p) for p in data.cell.pbc) == (False, False, False)
    np.testing.assert_allclose(np.asarray(data.cell[:, 3]), BOX[:, 0], atol=0)
    np.testing.assert_allclose(np.diag(np.asarray(data.cell[:, :3])), BOX[:, 1] - BOX[:, 0])
    pid = np.asarray(data.particles["Particle Identifier"])
    got = _by_id(pid, pid, data.particles["Position"], data.particles["Radius"])
    want = _by_id(s1.ids, s1.ids + 1, s1.position, s1.radius)
    assert np.array_equal(got[0], want[0])
    np.testing.assert_allclose(got[1], want[1], rtol=0, atol=1e-15)
    np.testing.assert_allclose(got[2], want[2], rtol=1e-6)  # OVITO keeps radii in float32


def test_ovito_reads_vtk_points_as_positions(run0):
    io = _ovito()
    pvd = export_run(run0, "vtk")
    s1 = _stored(run0, 1)
    data = io.import_file(str(pvd.parent / "snapshot_000001.vtp")).compute()
    names = list(data.particles.keys())
    assert "Position" in names and "position" not in names
    np.testing.assert_array_equal(np.asarray(data.particles["Position"]), s1.position)
    np.testing.assert_allclose(np.asarray(data.particles["Radius"]), s1.radius, rtol=1e-6)
    np.testing.assert_array_equal(np.asarray(data.particles["Velocity"]), s1.velocity)
    assert np.array_equal(np.asarray(data.particles["Particle Identifier"]), s1.ids)
    # the collection: one frame per snapshot
    assert io.import_file(str(pvd)).num_frames == 2


def test_ovito_reads_the_gsd_export(run0):
    io = _ovito()
    pytest.importorskip("gsd.hoomd", reason=f"gsd not installed ({READERS})")
    path = export_run(run0, "gsd")
    s1 = _stored(run0, 1)
    data = io.import_file(str(path)).compute(1)
    centre = BOX.mean(axis=1)
    np.testing.assert_allclose(np.asarray(data.particles["Position"]) + centre, s1.position,
                               rtol=0, atol=1e-15)
    np.testing.assert_allclose(np.asarray(data.particles["Radius"]), s1.radius, rtol=1e-6)


# --- VTK (ParaView's reader) and GSD --------------------------------------------------


def test_vtk_reader_sees_points_and_point_data(run0):
    vtk = pytest.importorskip("vtk", reason=f"VTK not installed ({READERS})")
    pvd = export_run(run0, "vtk")
    s1 = _stored(run0, 1)
    r = vtk.vtkXMLPolyDataReader()
    r.SetFileName(str(pvd.parent / "snapshot_000001.vtp"))
    r.Update()
    poly = r.GetOutput()
    from vtk.util.numpy_support import vtk_to_numpy

    assert poly.GetNumberOfPoints() == s1.n and poly.GetNumberOfVerts() == s1.n
    assert poly.GetPoints().GetData().GetName() == "Points"
    np.testing.assert_array_equal(vtk_to_numpy(poly.GetPoints().GetData()), s1.position)
    pd = poly.GetPointData()
    np.testing.assert_array_equal(vtk_to_numpy(pd.GetArray("radius")), s1.radius)
    assert sorted(vtk_to_numpy(pd.GetArray("type")).tolist()) == [1] * 5 + [3, 3]
    # our own reader agrees
    pos, data = read_vtp_points(pvd.parent / "snapshot_000001.vtp")
    assert np.array_equal(pos, s1.position) and np.array_equal(data["Velocity"], s1.velocity)


def test_gsd_export_round_trips(run0):
    hoomd = pytest.importorskip("gsd.hoomd", reason=f"gsd not installed ({READERS})")
    path = export_run(run0, "gsd")
    with hoomd.open(str(path)) as traj:
        assert len(traj) == 2
        fr = traj[1]
    s1 = _stored(run0, 1)
    assert fr.configuration.step == 20
    np.testing.assert_allclose(fr.configuration.box[:3], BOX[:, 1] - BOX[:, 0])
    origin = fr.log["heapflow/origin"]
    np.testing.assert_array_equal(fr.particles.position + origin, s1.position)
    assert np.array_equal(fr.log["particles/heapflow_id"], s1.ids)
    assert [fr.particles.types[i] for i in fr.particles.typeid].count("static") == 2
    np.testing.assert_array_equal(fr.particles.diameter, 2 * s1.radius)


def test_export_command_line(run0, capsys):
    assert main(["export", str(run0), "--format", "lammps-dump", "-o",
                 str(run0 / "out")]) == 0
    assert (run0 / "out" / "run.dump").is_file()
    assert main(["export", str(run0), "--format", "xyz"]) == 2
    assert "gsd" in capsys.readouterr().err
