"""LAMMPS ``dump local`` contact files (heapflow.io.local_dump): the column roles, the
sign and order of the canonical contact list, units, damaged frames, and what LAMMPS's
``compute pair/local`` really writes (checked against LAMMPS's own per-atom forces)."""

import numpy as np
import pytest

from heapflow.errors import DataFileError
from heapflow.io.local_dump import force_scale, iter_pair_local, parse_roles

HEAD = """ITEM: TIMESTEP
{step}
ITEM: NUMBER OF ENTRIES
{n}
ITEM: BOX BOUNDS ff ff ff
0 0.2
0 0.012
0 0.3
ITEM: ENTRIES {names}
"""


def write(path, frames, names="index c_pid[1] c_pid[2] c_pf[1] c_pf[2] c_pf[3]",
          units=None):
    text = []
    for step, rows in frames:
        if units:
            text.append(f"ITEM: UNITS\n{units}\n")
        text.append(HEAD.format(step=step, n=len(rows), names=names))
        text += [" ".join(str(v) for v in r) + "\n" for r in rows]
    path.write_text("".join(text))
    return path


def test_pairs_come_out_with_the_lower_id_first_and_the_force_on_it(tmp_path):
    rows = [(1, 7, 3, 1.0, 2.0, 3.0),  # id1 > id2: the force on 3 from 7 is -(1, 2, 3)
            (2, 2, 9, 0.5, 0.0, 0.0),
            (3, 4, 5, 0.0, 0.0, 0.0)]  # a neighbour pair that does not touch: dropped
    f = list(iter_pair_local(write(tmp_path / "c.dump", [(100, rows)])))
    assert len(f) == 1 and f[0].timestep == 100 and f[0].n_rows == 3
    np.testing.assert_array_equal(f[0].ids_a, [2, 3])
    np.testing.assert_array_equal(f[0].ids_b, [9, 7])
    np.testing.assert_allclose(f[0].force, [[0.5, 0, 0], [-1, -2, -3]])
    assert not f[0].has_tangential


def test_eight_columns_add_the_tangential_force_and_roles_can_be_given(tmp_path):
    names = "index c_pid[1] c_pid[2] c_pf[1] c_pf[2] c_pf[3] c_pf[4] c_pf[5] c_pf[6]"
    p = write(tmp_path / "c.dump", [(5, [(1, 1, 2, 1.0, 0.0, 0.0, 0.0, 0.25, 0.0)])], names)
    (fr,) = iter_pair_local(p)
    assert fr.has_tangential
    np.testing.assert_allclose(fr.force, [[1.0, 0.25, 0.0]])
    # the same columns read with the tangential ones skipped
    (fr,) = iter_pair_local(p, roles="id1,id2,fx,fy,fz,skip,skip,skip")
    np.testing.assert_allclose(fr.force, [[1.0, 0.0, 0.0]])
    # another count is refused with the option to use
    p9 = write(tmp_path / "c9.dump", [(5, [(1, 1, 2, 1.0, 0, 0, 0, 0, 0, 7)])],
               names + " c_pf[7]")
    with pytest.raises(DataFileError, match="--contact-columns"):
        list(iter_pair_local(p9))


@pytest.mark.parametrize("spec, match", [
    ("id1,id2,fx,fy", "'fz' exactly once"), ("id1,id2,fx,fy,fz,ftx", "all of ftx"),
    ("id1,id2,fx,fy,fz,bogus", "unknown column role 'bogus'")])
def test_bad_roles_are_one_line_errors(spec, match):
    with pytest.raises(DataFileError, match=match):
        parse_roles(spec)


def test_units_scale_the_force(tmp_path):
    p = write(tmp_path / "c.dump", [(1, [(1, 1, 2, 1.0, 0.0, 0.0)])], units="cgs")
    (fr,) = iter_pair_local(p)
    assert fr.force[0, 0] == pytest.approx(1e-5)  # one dyne
    assert force_scale("micro") == pytest.approx(1e-15 * 1e-6 / 1e-12)  # pg um / us^2
    assert force_scale("metal") == pytest.approx(1.602176634e-9)
    with pytest.raises(DataFileError, match="lj"):
        force_scale("lj")


def test_a_cut_last_frame_ends_the_record_and_a_bad_middle_is_refused(tmp_path):
    good = [(1, 1, 2, 1.0, 0.0, 0.0)]
    p = write(tmp_path / "c.dump", [(1, good), (2, good + [(2, 2, 3, 1.0, 0.0, 0.0)])])
    text = p.read_text().rstrip("\n").rsplit("\n", 1)[0] + "\n"  # the last row cut
    p.write_text(text)
    damaged = []
    frames = list(iter_pair_local(p, damaged=damaged))
    assert [f.timestep for f in frames] == [1] and "cut short" in damaged[0]
    with pytest.raises(DataFileError, match="cut short"):
        list(iter_pair_local(p))
    bad = write(tmp_path / "bad.dump", [(1, [(1, 1, 2, "x", 0.0, 0.0)]), (2, good)])
    with pytest.raises(DataFileError, match=r"bad.dump:\d+: a contact row is not numbers"):
        list(iter_pair_local(bad))
    custom = tmp_path / "atoms.dump"
    custom.write_text("ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n1\n")
    with pytest.raises(DataFileError, match="dump local"):
        list(iter_pair_local(custom))


def test_what_lammps_writes_sums_to_its_own_per_atom_forces(tmp_path):
    """Three touching spheres sliding past each other (the tangential springs loaded),
    damping off: the reader's normal + tangential force summed over each atom's contacts
    is the force LAMMPS integrates (dump custom fx fy fz), to the dumps' 6 digits."""
    pytest.importorskip("lammps")
    from heapflow.backends.lammps_env import new_lammps
    from heapflow.io.dump import read_dump

    lmp = new_lammps()
    loc, atoms = tmp_path / "pairs.dump", tmp_path / "atoms.dump"
    lmp.commands_string(f"""
units si
atom_style sphere
boundary f f f
newton off
comm_modify vel yes
region box block -0.01 0.01 -0.01 0.01 -0.01 0.01
create_box 1 box
create_atoms 1 single 0.0 0.0 0.0
create_atoms 1 single 0.0019 0.0003 0.0
create_atoms 1 single 0.0 0.0019 0.0002
set group all diameter 0.002
set group all density 2500
velocity all set 0 0 0
set atom 2 vx 0.0 vy 0.05 vz 0.0
set atom 3 vx 0.03 vy 0.0 vz 0.01
pair_style granular
pair_coeff * * hooke 1000.0 1.0 tangential linear_history 285.7 0.0 0.4 damping coeff_restitution
fix 1 all nve/sphere
timestep 1e-6
compute pid all property/local patom1 patom2
compute pf all pair/local fx fy fz p1 p2 p3
dump d all local 5 {loc} index c_pid[1] c_pid[2] c_pf[*]
dump a all custom 5 {atoms} id fx fy fz x y z vx radius
dump_modify a sort id
run 5
""")
    lmp.close()
    frames = list(iter_pair_local(loc))
    assert [f.timestep for f in frames] == [0, 5]
    last = frames[-1]
    assert last.has_tangential and len(last.ids_a) == 2
    per_atom = np.zeros((4, 3))
    np.add.at(per_atom, last.ids_a, last.force)
    np.add.at(per_atom, last.ids_b, -last.force)
    ref = read_dump(atoms)[-1]
    f_lammps = np.column_stack([ref["fx"], ref["fy"], ref["fz"]])
    np.testing.assert_allclose(per_atom[ref["id"]], f_lammps, rtol=2e-5,
                               atol=1e-6 * np.abs(f_lammps).max())
    # the tangential part matters at that precision: without it the sums are off
    normal_only = list(iter_pair_local(loc, roles="id1,id2,fx,fy,fz,skip,skip,skip"))[-1]
    per_atom[:] = 0
    np.add.at(per_atom, normal_only.ids_a, normal_only.force)
    np.add.at(per_atom, normal_only.ids_b, -normal_only.force)
    assert np.abs(per_atom[ref["id"]] - f_lammps).max() > 1e-4 * np.abs(f_lammps).max()


def test_analyze_takes_contacts_only_with_cg_and_checks_the_roles_first(tmp_path, capsys):
    from heapflow.cli import main

    p = write(tmp_path / "c.dump", [(1, [(1, 1, 2, 1.0, 0.0, 0.0)])])
    out = tmp_path / "f.nc"
    assert main(["analyze", str(tmp_path), "-o", str(out), "--contacts", str(p)]) == 2
    assert "--contacts: with --cg" in capsys.readouterr().err
    assert main(["analyze", str(tmp_path), "-o", str(out), "--cg", "gauss",
                 "--contact-columns", "id1,id2,fx"]) == 2
    assert "--contact-columns: needs the role 'fy'" in capsys.readouterr().err
    assert not out.exists()


def test_dump_kind_tells_atom_dumps_from_contact_files(tmp_path):
    from heapflow.io.dump import dump_kind, looks_like_dump

    p = write(tmp_path / "c.dump", [(1, [(1, 1, 2, 1.0, 0.0, 0.0)])])
    a = tmp_path / "a.dump"
    a.write_text("ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n1\nITEM: BOX BOUNDS ff ff ff\n"
                 "0 1\n0 1\n0 1\nITEM: ATOMS id x y z\n1 0.5 0.5 0.5\n")
    assert dump_kind(p) == "local" and not looks_like_dump(p)
    assert dump_kind(a) == "atoms" and looks_like_dump(a)
    assert dump_kind(tmp_path) is None
