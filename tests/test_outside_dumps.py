"""Other people's LAMMPS dumps (issue 30): tilted boxes, crashed runs, optional columns and
atom types, and ``fix ave/chunk`` files as a field source."""

import subprocess

import numpy as np
import pytest

from heapflow.analysis.pipeline import analyze_runs
from heapflow.analysis.synthetic import SyntheticHeap, dump_frames
from heapflow.errors import DataFileError
from heapflow.io.dump import read_dump, write_dump

HEAP = SyntheticHeap(W=0.1, q1=11e-4, q2=35e-4, C=0.02, h_wall=0.008)
TIMES = np.round(np.arange(-0.2125, 0.40, 0.025), 6)
OPTS = dict(width=HEAP.W, gap=0.004, q1=HEAP.q1, q2=HEAP.q2, feed_zone_width=0.02,
            diameter=0.002, phi_bar=0.58)


@pytest.fixture(scope="module")
def frames():
    return dump_frames(HEAP, TIMES, seed=1)


def _write_frames(folder, frames, **kw):
    folder.mkdir(parents=True, exist_ok=True)
    for fr in frames:
        write_dump(folder / f"dump.{fr['timestep']}", [fr], **kw)
    return folder


# --- tilted boxes --------------------------------------------------------------------


def _tilted_text(pos, extra, lo, hi, tilt, time=None, step=0, scaled=True):
    """A frame as LAMMPS writes a restricted triclinic box: the bounding box from the
    LAMMPS manual's formulas, the tilt factors, and scaled coordinates solved from the
    Cartesian ``pos`` (or ``pos`` itself when not ``scaled``)."""
    (xlo, ylo, zlo), (xhi, yhi, zhi) = lo, hi
    xy, xz, yz = tilt
    edges = np.array([[xhi - xlo, 0, 0], [xy, yhi - ylo, 0], [xz, yz, zhi - zlo]])
    bounds = [(xlo + min(0, xy, xz, xy + xz), xhi + max(0, xy, xz, xy + xz), xy),
              (ylo + min(0, yz), yhi + max(0, yz), xz), (zlo, zhi, yz)]
    if scaled:
        coords = np.linalg.solve(edges.T, (pos - np.array(lo)).T).T  # pos = lo + s edges
        names = "xs ys zs"
    else:
        coords, names = pos, "x y z"
    out = [] if time is None else ["ITEM: TIME", repr(float(time))]
    out += ["ITEM: TIMESTEP", str(step), "ITEM: NUMBER OF ATOMS", str(len(pos)),
            "ITEM: BOX BOUNDS xy xz yz ff ff ff"]
    out += [" ".join(repr(float(v)) for v in row) for row in bounds]
    out.append(f"ITEM: ATOMS id type {names} vx vy vz radius")
    for i, (c, e) in enumerate(zip(coords, extra, strict=True)):
        out.append(f"{i + 1} 1 " + " ".join(repr(float(v)) for v in (*c, *e)))
    return "\n".join(out) + "\n"


@pytest.mark.parametrize("tilt", [(0.004, 0.0, 0.0), (-0.003, 0.002, -0.0005),
                                  (0.0, -0.006, 0.001)])
def test_tilted_box_scaled_and_unscaled_give_the_positions(tmp_path, tilt):
    """Positions chosen in the box, written as a triclinic dump with scaled coordinates
    (solved from the edge vectors) and with unscaled ones: both read back as the
    positions; the old per-axis conversion with the bounding box is centimetres off."""
    rng = np.random.default_rng(4)
    n = 200
    lo, hi = (-0.002, -0.001, 0.0), (0.102, 0.005, 0.05)
    s = rng.uniform(0, 1, (n, 3))
    edges = np.array([[hi[0] - lo[0], 0, 0], [tilt[0], hi[1] - lo[1], 0],
                      [tilt[1], tilt[2], hi[2] - lo[2]]])
    pos = np.array(lo) + s @ edges
    extra = np.column_stack([rng.normal(size=(n, 3)), rng.uniform(9e-4, 1.1e-3, n)])
    for scaled in (True, False):
        p = tmp_path / f"tilt_{scaled}.dump"
        p.write_text(_tilted_text(pos, extra, lo, hi, tilt, scaled=scaled))
        (fr,) = read_dump(p)
        np.testing.assert_allclose(fr.position, pos, rtol=0, atol=1e-15)
        np.testing.assert_array_equal(fr["radius"], extra[:, 3])
        assert fr.cell is not None and np.allclose(fr.cell, edges, atol=1e-15)
    # what the reader did before: each scaled coordinate on its bounding-box axis
    b = np.array([[lo[0] + min(0, tilt[0], tilt[1], tilt[0] + tilt[1]),
                   hi[0] + max(0, tilt[0], tilt[1], tilt[0] + tilt[1])],
                  [lo[1] + min(0, tilt[2]), hi[1] + max(0, tilt[2])], [lo[2], hi[2]]])
    naive = b[:, 0] + s * (b[:, 1] - b[:, 0])
    assert np.abs(naive - pos).max() > 1e-3


def test_general_triclinic_box_and_incomplete_scaled_columns(tmp_path):
    """``ITEM: BOX BOUNDS abc origin``: r = origin + xs a + ys b + zs c; a tilted box with
    only some scaled columns is one line naming the file and line."""
    a, b, c, o = [0.1, 0.0, 0.0], [0.001, 0.004, 0.0], [-0.002, 0.0005, 0.05], [0.0, 0.0, 0.0]
    s = np.array([[0.5, 0.5, 0.5], [0.0, 1.0, 0.2], [1.0, 0.0, 1.0]])
    want = np.array(o) + s @ np.array([a, b, c])
    rows = "\n".join(" ".join(map(str, v + [o[k]])) for k, v in enumerate((a, b, c)))
    text = ("ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n3\nITEM: BOX BOUNDS abc origin ff ff ff\n"
            f"{rows}\nITEM: ATOMS id xs ys zs vx radius\n"
            + "".join(f"{i + 1} {r[0]} {r[1]} {r[2]} 0 0.001\n" for i, r in enumerate(s)))
    p = tmp_path / "general.dump"
    p.write_text(text)
    np.testing.assert_allclose(read_dump(p)[0].position, want, rtol=0, atol=1e-15)
    bad = tmp_path / "mixed.dump"
    pos = np.array([[0.05, 0.002, 0.01]])
    bad.write_text(_tilted_text(pos, [[0, 0, 0, 0.001]], (0, 0, 0), (0.1, 0.004, 0.05),
                                (0.001, 0, 0)).replace("xs ys zs", "xs y zs"))
    with pytest.raises(DataFileError, match=r"mixed.dump: line 9: scaled coordinates in a "
                                            r"tilted box need all of xs ys zs"):
        read_dump(bad)


def test_lammps_own_triclinic_dump_reads_as_its_unscaled_positions(tmp_path):
    """LAMMPS itself writes a tilted box (region prism) with x y z and xs ys zs: the
    scaled columns read back as LAMMPS's own Cartesian positions."""
    from heapflow.backends.lammps_env import lmp_executable

    deck = """units si
atom_style sphere
boundary f f f
region box prism -0.002 0.102 -0.001 0.005 0 0.05 0.004 -0.003 0.0008
create_box 1 box
create_atoms 1 random 300 4711 NULL
set type 1 diameter 0.002
velocity all create 1.0 99 dist gaussian
dump a all custom 1 pos.dump id x y z vx radius
dump_modify a format float %.17g
dump b all custom 1 scaled.dump id xs ys zs vx radius
dump_modify b format float %.17g
run 0
"""
    (tmp_path / "in.tri").write_text(deck)
    res = subprocess.run([lmp_executable(), "-in", "in.tri", "-log", "none"], cwd=tmp_path,
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    assert "BOX BOUNDS xy xz yz" in (tmp_path / "scaled.dump").read_text()
    (ref,) = read_dump(tmp_path / "pos.dump")
    (got,) = read_dump(tmp_path / "scaled.dump")
    order = np.argsort(ref["id"]), np.argsort(got["id"])
    assert ref.n == got.n == 300
    np.testing.assert_allclose(got.position[order[1]], ref.position[order[0]], rtol=0,
                               atol=1e-12)


def test_a_heap_in_a_tilted_box_gives_the_numbers_of_the_plain_one(frames, tmp_path):
    """The synthetic heap's dumps written in a tilted box with scaled coordinates: the
    same fields as the orthogonal dumps (to rounding)."""
    ref = analyze_runs([_write_frames(tmp_path / "plain", frames)], **OPTS)
    tilted = tmp_path / "tilted"
    tilted.mkdir()
    for fr in frames:
        pos = np.column_stack([fr["x"], fr["y"], fr["z"]])
        extra = np.column_stack([fr["vx"], fr["vy"], fr["vz"], fr["radius"]])
        top = float(fr["box"][2, 1])
        (tilted / f"d.{fr['timestep']}").write_text(_tilted_text(
            pos, extra, (-0.002, 0.0, 0.0), (0.102, 0.004, top), (0.0005, -0.003, 0.0),
            time=fr["time"], step=fr["timestep"]))
    ds = analyze_runs([tilted], **OPTS)
    for v in ("surface_height", "flux", "velocity_x", "mean_slope", "packing_fraction"):
        np.testing.assert_allclose(ds[v].values, ref[v].values, rtol=1e-9, atol=1e-12,
                                   equal_nan=True, err_msg=v)


# --- crashed runs ----------------------------------------------------------------------


def _frame_lines(path):
    """The lines of a multi-frame dump and the line index where each frame starts."""
    lines = path.read_text().splitlines(keepends=True)
    starts = [k for k, ln in enumerate(lines) if ln.startswith("ITEM: TIME\n")]
    return lines, starts


def test_a_crashed_runs_cut_last_frame_ends_the_record(frames, tmp_path, capsys):
    """One file with every frame, the last cut inside an atom line (plain and gzipped,
    cut inside the compressed stream): the analysis uses every whole frame (the fields of
    the file without the last frame) and says which frame was left out and where."""
    import gzip

    from heapflow.cli import main

    whole = tmp_path / "whole"
    whole.mkdir()
    write_dump(whole / "run.dump", frames[:-1])
    ref = analyze_runs([whole], **OPTS)
    crashed = tmp_path / "crashed"
    crashed.mkdir()
    p = write_dump(crashed / "run.dump", frames)
    lines, starts = _frame_lines(p)
    cut = starts[-1] + 9 + 40  # 40 atoms into the last frame, then half a line
    p.write_text("".join(lines[:cut]) + lines[cut][:12])
    ds = analyze_runs([crashed], **OPTS)
    for v in ("surface_height", "flux", "h_dev", "mean_slope", "x_front"):
        np.testing.assert_array_equal(ds[v].values, ref[v].values, err_msg=v)
    note = ds.attrs["frame_damage"]
    assert note.startswith("warning: 1 damaged dump frame(s) left out")
    assert f"{p} line {cut + 1}" in note and f"timestep {frames[-1]['timestep']}" in note
    assert "the record ends at t = " in note and "crashed run" in note
    gz = tmp_path / "gz"
    gz.mkdir()
    blob = gzip.compress(write_dump(tmp_path / "all.dump", frames).read_bytes())
    (gz / "run.dump.gz").write_bytes(blob[: int(0.97 * len(blob))])
    dg = analyze_runs([gz], **OPTS)
    assert "damaged dump frame(s) left out" in dg.attrs["frame_damage"]
    assert dg.sizes["t"] >= ref.sizes["t"] - 1
    nc = tmp_path / "f.nc"
    capsys.readouterr()
    assert main(["analyze", str(crashed), "-o", str(nc), "--quiet", "--width", "0.1",
                 "--gap", "0.004", "--q1", "11 cm^2/s", "--q2", "35 cm^2/s",
                 "--phi-bar", "0.58"]) == 0
    out = " ".join(capsys.readouterr().out.split())
    assert "warning: 1 damaged dump frame(s) left out" in out and f"line {cut + 1}" in out




def _tiny(step, x=0.01):
    return (f"ITEM: TIMESTEP\n{step}\nITEM: NUMBER OF ATOMS\n2\nITEM: BOX BOUNDS ff ff ff\n"
            f"0 0.1\n0 0.004\n0 0.05\nITEM: ATOMS id x y z vx radius\n"
            f"1 {x} 0.002 0.001 0 0.001\n2 0.03 0.002 0.001 0.1 0.001\n")


@pytest.mark.parametrize("case", ["atoms header cut", "timestep glued", "header glued",
                                  "count line cut"])
def test_frames_cut_anywhere_are_left_out_and_the_rest_read(tmp_path, case):
    """Frames cut at any place of their header or atoms, with or without the next frame
    glued to the cut: the whole frames are read (every one of them), the damaged one is
    named with its line."""
    from heapflow.io.dump import iter_dump, scan_dump

    a, b, c = _tiny(100), _tiny(200, 0.02), _tiny(300, 0.03)
    if case == "atoms header cut":  # a crash inside the last frame's ITEM: ATOMS line
        text, want, line = a + b + c[: c.index("ITEM: ATOMS") + 15], [100, 200], 31
    elif case == "timestep glued":  # cut after the timestep's first digits, then appended
        text, want, line = a + b + "ITEM: TIMESTEP\n3" + c, [100, 200, 300], 24
    elif case == "header glued":  # cut inside a box line, the next frame glued
        text, want, line = a + c[:70] + b, [100, 200], 17
    else:  # NUMBER OF ATOMS cut to nothing, the next frame on the following line
        text, want, line = a + "ITEM: TIMESTEP\n150\nITEM: NUMBER OF ATOMS\n\n" + b, \
            [100, 200], 15
    p = tmp_path / "d.dump"
    p.write_text(text)
    dmg = []
    assert [h.timestep for h in scan_dump(p, damaged=dmg)] == want
    dmg2 = []
    got = [f.timestep for f in iter_dump(p, damaged=dmg2)]
    assert got == want and len(dmg) == len(dmg2) == 1
    assert dmg[0].line == dmg2[0].line == line, dmg[0]
    with pytest.raises(DataFileError, match=str(p)):
        list(iter_dump(p))  # without a list, still an error (one line)

def test_coarse_graining_reads_a_crashed_run_too(frames, tmp_path):
    """--cg on the crashed file: the CG fields of the file without its cut last frame,
    and the same warning."""
    from heapflow.analysis.cg import analyze_run_cg

    short = frames[:8]
    whole = tmp_path / "whole"
    whole.mkdir()
    write_dump(whole / "run.dump", short[:-1])
    crashed = tmp_path / "crashed"
    crashed.mkdir()
    p = write_dump(crashed / "run.dump", short)
    lines, starts = _frame_lines(p)
    p.write_text("".join(lines[:starts[-1] + 30]) + lines[starts[-1] + 30][:9])
    opts = {k: v for k, v in OPTS.items() if k != "phi_bar"}
    ref = analyze_run_cg(whole, "gauss", 0.004, source="dumps", **opts)
    ds = analyze_run_cg(crashed, "gauss", 0.004, source="dumps", **opts)
    assert "warning: 1 damaged dump frame(s) left out" in ds.attrs["frame_damage"]
    for v in ("packing_fraction", "velocity_x", "surface_height"):
        np.testing.assert_array_equal(ds[v].values, ref[v].values, err_msg=v)

def test_a_damaged_frame_in_the_middle_is_skipped_or_refused_where_the_fits_need_it(
        frames, tmp_path, capsys):
    """A frame cut short in the middle of one multi-frame file (the next frame follows
    at once, glued to the cut line as a restarted run appends): outside the windows the
    fits need it is left out with a warning (the fields of the file without it); inside
    them (the reference window, or after the change) the analysis stops naming it."""
    from heapflow.cli import main

    def damaged_file(folder, k):
        folder.mkdir()
        p = write_dump(folder / "run.dump", frames)
        lines, starts = _frame_lines(p)
        cut = starts[k] + 9 + 20
        glued = lines[cut][:7] + lines[starts[k + 1]]  # half a line, then the next frame
        p.write_text("".join(lines[:cut]) + glued + "".join(lines[starts[k + 1] + 1:]))
        return p, cut + 1

    without = tmp_path / "without"
    without.mkdir()
    write_dump(without / "run.dump", frames[:1] + frames[2:])
    opts = dict(OPTS, reference_window=0.1)
    ref = analyze_runs([without], **opts)
    p, line = damaged_file(tmp_path / "early", 1)  # t = -0.1875 s: before the window
    ds = analyze_runs([tmp_path / "early"], **opts)
    for v in ("surface_height", "flux", "h_dev", "mean_slope"):
        np.testing.assert_array_equal(ds[v].values, ref[v].values, err_msg=v)
    note = ds.attrs["frame_damage"]
    assert f"{p} line {line} (timestep {frames[1]['timestep']}, t = -0.1875 s" in note
    assert "record ends" not in note
    # the same frame inside the default 0.5 s reference window: refused, named
    with pytest.raises(DataFileError, match=rf"run.dump: line {line}: a damaged frame in "
                                            r"the middle of the record \(timestep \d+, "
                                            r"t = -0.1875 s.*windows the fits need"):
        analyze_runs([tmp_path / "early"], **OPTS)
    k = int(np.flatnonzero(TIMES > 0.1)[0])  # after the change
    p2, line2 = damaged_file(tmp_path / "late", k)
    capsys.readouterr()
    assert main(["analyze", str(tmp_path / "late"), "-o", str(tmp_path / "f.nc"),
                 "--quiet", "--width", "0.1", "--gap", "0.004", "--q1", "11 cm^2/s",
                 "--q2", "35 cm^2/s", "--reference-window", "0.1 s"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"line {line2}: a damaged frame in the middle" in err[0], err
    assert f"t = {TIMES[k]:.4g} s" in err[0] and not (tmp_path / "f.nc").exists()


# --- optional columns and atom types ---------------------------------------------------


def test_dumps_without_id_and_with_several_types(frames, tmp_path, capsys):
    """A dump without id (the docs: not needed) gives the fields of the full column set;
    several atom types are pooled, said in one line naming the types and counts, and
    each frame keeps the type of every particle."""
    from heapflow.analysis.dumpset import DumpSeries
    from heapflow.cli import main

    ref = analyze_runs([_write_frames(tmp_path / "full", frames)], **OPTS)
    assert "atom_types" not in ref.attrs  # one type: nothing to say
    no_id = _write_frames(tmp_path / "noid", frames,
                          columns=("type", "x", "y", "z", "vx", "vy", "vz", "radius"))
    assert "ITEM: ATOMS type x y" in next(no_id.iterdir()).read_text()
    ds = analyze_runs([no_id], **OPTS)
    for v in ("surface_height", "flux", "mean_slope"):
        np.testing.assert_array_equal(ds[v].values, ref[v].values, err_msg=v)
    # diameter instead of radius, no id, type, vy, vz
    with_d = [dict(fr, diameter=2 * fr["radius"]) for fr in frames]
    minimal = _write_frames(tmp_path / "minimal", with_d, columns=("x", "y", "z", "vx",
                                                                    "diameter"))
    dm = analyze_runs([minimal], **OPTS)
    np.testing.assert_allclose(dm["flux"].values, ref["flux"].values, rtol=1e-12,
                               atol=1e-15, equal_nan=True)
    typed = []
    for fr in frames:
        g = dict(fr)
        g["type"] = np.where(fr["y"] > 0.002, 2, 1)  # back and front halves
        typed.append(g)
    folder = _write_frames(tmp_path / "typed", typed)
    dt = analyze_runs([folder], **OPTS)
    last = typed[-1]["type"]
    want = (f"atom types: 2 types pooled into one set of fields (no per-type fields; last "
            f"frame: type 1: {int((last == 1).sum())}, type 2: {int((last == 2).sum())})")
    assert dt.attrs["atom_types"] == want
    np.testing.assert_array_equal(dt["flux"].values, ref["flux"].values)
    ser = DumpSeries(sorted(folder.iterdir()))
    for fr, src in zip(ser, sorted(typed, key=lambda f: f["time"]), strict=True):
        np.testing.assert_array_equal(fr.type, src["type"])
    capsys.readouterr()
    assert main(["analyze", str(folder), "-o", str(tmp_path / "t.nc"), "--quiet",
                 "--width", "0.1", "--gap", "0.004", "--q1", "11 cm^2/s", "--q2",
                 "35 cm^2/s"]) == 0
    assert "atom types: 2 types pooled" in " ".join(capsys.readouterr().out.split())


# --- fix ave/chunk files ---------------------------------------------------------------

CHUNK_DECK = """units si
atom_style sphere
boundary f f f
region box block 0 0.04 -0.001 0.005 0 0.02
create_box 1 box
create_atoms 1 single 0.005 0.002 0.003
create_atoms 1 single 0.006 0.002 0.003
create_atoms 1 single 0.0155 0.002 0.003
set atom 1 diameter 0.002 density 2500 vx 0.1
set atom 2 diameter 0.002 density 2500 vx 0.3
set atom 3 diameter 0.002 density 2500 vx 1.0
comm_modify cutoff 0.01
timestep 0.001
fix 1 all nve/sphere
"""
CHUNK_FIXES = {"all": "norm all", "none": "norm none", "running": "ave running",
               "window": "ave window 2"}
X0, VX = np.array([0.005, 0.006, 0.0155]), np.array([0.1, 0.3, 1.0])


@pytest.fixture(scope="module")
def chunk_files(tmp_path_factory):
    """Three atoms moving through bins at known speeds (no forces), averaged by LAMMPS's
    fix ave/chunk every step over blocks of 5, in each setting read here."""
    from heapflow.backends.lammps_env import lmp_executable

    out = tmp_path_factory.mktemp("chunks")
    lines = [CHUNK_DECK]
    for name, opt in CHUNK_FIXES.items():
        lines.append(f"compute b{name} all chunk/atom bin/2d x 0.0 0.01 z 0.0 0.002 units box")
        lines.append(f"fix {name} all ave/chunk 1 5 5 b{name} vx density/mass density/number "
                     f"{opt} file {name}.txt")
    lines.append("run 20")
    (out / "in.chk").write_text("\n".join(lines) + "\n")
    res = subprocess.run([lmp_executable(), "-in", "in.chk", "-log", "none"], cwd=out,
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stdout[-2000:]
    return out


def test_ave_chunk_files_read_as_lammps_averages(chunk_files, tmp_path):
    """The blocks equal the averages computed here from the atoms' known paths (count,
    atoms' mean vx, mass per bin volume); running and window means undone give the
    plain blocks; norm none divided by the count gives the atoms' mean."""
    from heapflow.io.ave_chunk import read_ave_chunk

    one = read_ave_chunk(chunk_files / "all.txt")
    assert one.header.startswith("# Chunk-averaged data for fix all")
    np.testing.assert_allclose(one.coord1, [0.005, 0.015, 0.025, 0.035])
    assert one.coord2.size == 10 and list(one.timesteps) == [5, 10, 15, 20]
    mass = 2500 * np.pi / 6 * 0.002**3
    vbin = 0.01 * 0.002 * 0.006  # bin/2d: both widths x the box's y length
    for b, step in enumerate(one.timesteps):
        ks = np.arange(step - 4, step + 1)  # the five samples of the block
        ix = np.floor((X0[None, :] + VX[None, :] * 1e-3 * ks[:, None]) / 0.01).astype(int)
        for j in range(4):
            inside = ix == j
            n = inside.sum()
            assert one.ncount[b, j, 1] == pytest.approx(n / 5)
            if n:
                vx_mean = (VX[None, :] * inside).sum() / n
                assert one.values["vx"][b, j, 1] == pytest.approx(vx_mean, rel=1e-5)
            assert one.values["density/mass"][b, j, 1] == pytest.approx(
                n / 5 * mass / vbin, rel=1e-5)
        assert np.all(one.ncount[b][:, [0, *range(2, 10)]] == 0)
    assert np.isnan(one.mean_value("vx")[0, 3, 1])  # an empty bin has no mean
    for name, ave in (("running", "running"), ("window", "window:2")):
        f = read_ave_chunk(chunk_files / f"{name}.txt", ave=ave)
        for c in ("vx", "density/mass", "density/number"):
            np.testing.assert_allclose(f.values[c], one.values[c], rtol=2e-5,
                                       atol=2e-5 * np.abs(one.values[c]).max(), err_msg=c)
        np.testing.assert_allclose(f.ncount, one.ncount, atol=1e-5)
        raw = read_ave_chunk(chunk_files / f"{name}.txt")  # taken as "one": not the blocks
        assert not np.allclose(raw.values["vx"], one.values["vx"])
    none = read_ave_chunk(chunk_files / "none.txt", norm="none")
    assert not np.allclose(none.values["vx"], one.values["vx"])
    np.testing.assert_allclose(none.mean_value("vx"), one.mean_value("vx"), rtol=1e-5,
                               equal_nan=True)


def test_ave_chunk_crash_resume_and_bad_files(chunk_files, tmp_path):
    """A block cut by the end of the file is left out and said; a resumed run's appended
    header and re-written blocks (the later copies win); other chunk styles and garbage
    are one line naming the file and line."""
    from heapflow.io.ave_chunk import read_ave_chunk

    text = (chunk_files / "all.txt").read_text()
    lines = text.splitlines(keepends=True)
    cut = tmp_path / "cut.txt"
    cut.write_text("".join(lines[:-7]))
    c = read_ave_chunk(cut)
    assert list(c.timesteps) == [5, 10, 15]
    assert "the block of timestep 20 is cut off by the end of the file" in c.damaged[0]
    again = tmp_path / "again.txt"
    blocks = [k for k, ln in enumerate(lines) if len(ln.split()) == 3 and not
              ln.startswith("#")]
    rewritten = [ln.replace(" 0.1 ", " 0.7 ") for ln in lines[blocks[2]:]]
    again.write_text(text + "".join(lines[:3]) + "".join(rewritten))
    a = read_ave_chunk(again)
    assert list(a.timesteps) == [5, 10, 15, 20]
    assert sum("written again" in d for d in a.damaged) == 2
    late = a.values["vx"][2:]  # the re-written blocks, with vx 0.1 changed to 0.7
    assert np.any(np.isclose(late, 0.7)) and not np.any(np.isclose(late, 0.1))
    np.testing.assert_array_equal(a.values["vx"][:2], read_ave_chunk(cut).values["vx"][:2])
    b1 = tmp_path / "bin1d.txt"
    b1.write_text("# Chunk-averaged data for fix 1 and group all\n# Timestep Number-of-chunks"
                  "\n# Chunk Coord1 Ncount vx\n100 1\n  1 0.5 3 0.1\n")
    with pytest.raises(DataFileError, match=r"bin1d.txt: the chunks are not bins of bin/2d"):
        read_ave_chunk(b1)
    bad = tmp_path / "bad.txt"
    bad.write_text("".join(lines[:5]) + "  2 0.005 0.003 x 0.1 1 1\n" + "".join(lines[6:]))
    with pytest.raises(DataFileError, match=r"bad.txt: line 6: expected 7 numbers"):
        read_ave_chunk(bad)
    with pytest.raises(DataFileError, match="not a LAMMPS fix ave/chunk file"):
        read_ave_chunk(write_dump(tmp_path / "d.dump", [dump_frames(HEAP, [0.0])[0]]))
    with pytest.raises(DataFileError, match="--chunk-ave: one, running or window:M"):
        read_ave_chunk(cut, ave="windows")


def test_lammps_deck_chunks_agree_with_our_sampling_of_the_same_run(tmp_path, capsys):
    """The standalone deck of the tests' small heap writes chunks.txt beside its dumps
    (samples every sampling interval, a block per window); ``analyze --chunks`` takes u
    and phi from it and the surface from the dumps. Against heapflow's own binning of the
    same dumps over the same intervals: the solid volume per window is the same to print
    precision, the bulk packing fraction within 0.02 (a grain is counted in the bin of its
    centre instead of shared among the bins it overlaps), the heap's total flux within 5 %
    (LAMMPS's vx is the atoms' mean, ours volume-weighted), and to 1e-5 with a
    volume-weighted velocity averaged by LAMMPS beside it."""
    import re

    from heapflow.analysis.base import DumpFrames
    from heapflow.analysis.dumpset import chunk_windows
    from heapflow.analysis.fields import ParticleFields
    from heapflow.backends.lammps_deck import write_deck
    from heapflow.backends.lammps_env import lmp_executable
    from heapflow.cli import main
    from heapflow.io.ave_chunk import read_ave_chunk
    from heapflow.io.netcdf import read_fields

    small = re.search(r'SMALL = """(.*?)"""', (__import__("pathlib").Path(__file__).parent
                                               / "test_lammps_heap.py").read_text(), re.S)
    cfg = tmp_path / "small.toml"
    cfg.write_text(small.group(1))
    deck = write_deck(cfg, tmp_path / "deck", dump_every=0.005, chunks=True)
    heap_in = (deck / "in.heap").read_text()
    assert "fix heapchunks all ave/chunk 400 2 800 heapbins vx" in heap_in
    assert "append chunks.txt" in (deck / "in.resume").read_text()
    extra = ("variable vol atom 4.0/3.0*PI*radius^3\nvariable vvx atom v_vol*vx\n"
             "fix vw all ave/chunk 400 2 800 heapbins v_vol v_vvx norm none format \" %.12g\""
             " file vw.txt\n")
    (deck / "in.heap").write_text(heap_in.replace("include in.feed", extra + "include in.feed"))
    res = subprocess.run([lmp_executable(), "-in", "in.heap", "-log", "none"], cwd=deck,
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0 and "heapflow: run complete" in res.stdout, res.stdout[-2000:]
    nc = tmp_path / "chunks.nc"
    capsys.readouterr()
    assert main(["analyze", str(deck), "-o", str(nc), "--quiet", "--chunks",
                 str(deck / "chunks.txt")]) == 0
    out = " ".join(capsys.readouterr().out.split())
    assert "flux: u and phi from LAMMPS fix ave/chunk" in out and "9 blocks every 0.01 s" in out
    ds = read_fields(nc)
    series = DumpFrames(sorted(deck.glob("dump.*.lammpstrj"))).series
    cf = read_ave_chunk(deck / "chunks.txt")
    t_end, interval, origin = chunk_windows(series, cf)
    r = ParticleFields(series, 0.04, 0.006, window=interval, t_origin=origin).run().results
    assert interval == pytest.approx(0.01) and list(r.frames_per_window[1:]) == [2] * 9
    wi = [int(np.flatnonzero(np.isclose(r.t, t))[0]) for t in ds.t.values]
    np.testing.assert_array_equal(ds.surface_height_fine.values, r.surface_height[wi])
    nz = min(r.z.size, ds.sizes["z"])
    phi_c, phi_d = ds.packing_fraction.values[:, :, :nz], r.packing_fraction[wi][:, :, :nz]
    u_c, u_d = ds.velocity_x.values[:, :, :nz], r.velocity_x[wi][:, :, :nz]
    # the same grains: the solid volume agrees but for the parts of grains pressed past
    # the walls and the floor by their contacts, which our bins cut off (measured on this
    # heap: 1e-7 to 4e-6 of the volume)
    np.testing.assert_allclose(phi_c.sum(axis=(1, 2)), phi_d.sum(axis=(1, 2)), rtol=1e-5)
    bulk = (phi_c > 0.45) & (phi_d > 0.45)
    assert bulk.sum() > 100 and abs(phi_c[bulk].mean() - phi_d[bulk].mean()) < 0.02

    def total_q(u, phi):
        return (np.nan_to_num(u) * phi).sum(axis=(1, 2)) * 0.002

    qc, qd = total_q(u_c, phi_c), total_q(u_d, phi_d)
    assert qd[1:].min() > 1e-5 and np.abs(qc / qd - 1)[1:].max() < 0.05
    vw = read_ave_chunk(deck / "vw.txt", norm="none")
    keep = (vw.coord1 > 0) & (vw.coord1 < 0.04)
    qv = vw.values["v_vvx"][:, keep][:, :, vw.coord2 > 0].sum(axis=(1, 2)) / (0.01 * 0.006)
    np.testing.assert_allclose(qv[-len(wi):], qd, rtol=1e-5)


@pytest.mark.slow  # three LAMMPS runs of the small heap: 36 s on the loaded machine
def test_deck_chunks_resume_and_phi_without_a_density(tmp_path):
    """The deck cut after its first restart and continued with in.resume appends to
    chunks.txt: the blocks equal an uninterrupted run's. Without a particle density phi
    comes from density/number and the dumps' mean grain volume: the solid volume of the
    heap within 1 % of density/mass's (the sizes are uniform in +-10 %)."""
    import re
    import shutil
    from pathlib import Path

    from heapflow.analysis.pipeline import analyze_run
    from heapflow.backends.lammps_deck import write_deck
    from heapflow.backends.lammps_env import lmp_executable
    from heapflow.io.ave_chunk import read_ave_chunk

    small = re.search(r'SMALL = """(.*?)"""', (Path(__file__).parent /
                                               "test_lammps_heap.py").read_text(), re.S)
    cfg = tmp_path / "small.toml"
    cfg.write_text(small.group(1))
    deck = write_deck(cfg, tmp_path / "deck", restart_every=0.02, dump_every=0.005,
                      chunks=True)
    part = tmp_path / "part"
    shutil.copytree(deck, part)
    lines = (part / "in.feed").read_text().splitlines()
    cut = next(i for i, ln in enumerate(lines) if ln.startswith("shell mv")) + 1
    (part / "in.feed").write_text("\n".join(lines[:cut]) + "\n")
    lmp = lmp_executable()
    for folder, deck_in in ((deck, "in.heap"), (part, "in.heap")):
        res = subprocess.run([lmp, "-in", deck_in, "-log", "none"], cwd=folder,
                             capture_output=True, text=True, timeout=300)
        assert res.returncode == 0, res.stdout[-2000:]
    first = read_ave_chunk(part / "chunks.txt").timesteps
    (part / "in.feed").write_text("\n".join(lines) + "\n")
    res = subprocess.run([lmp, "-in", "in.resume", "-log", "none"], cwd=part,
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0 and "heapflow: run complete" in res.stdout
    a, b = read_ave_chunk(part / "chunks.txt"), read_ave_chunk(deck / "chunks.txt")
    assert first.size < a.timesteps.size and np.array_equal(a.timesteps, b.timesteps)
    np.testing.assert_allclose(a.values["density/mass"], b.values["density/mass"], rtol=1e-9)
    np.testing.assert_allclose(a.values["vx"], b.values["vx"], rtol=1e-6, atol=1e-9)
    text = (deck / "chunks.txt").read_text().replace("density/mass", "c_mass")
    (deck / "nomass.txt").write_text(text)
    by_mass = analyze_run(deck, source="dumps", chunks={"path": deck / "chunks.txt"})
    by_number = analyze_run(deck, source="dumps", chunks={"path": deck / "nomass.txt"})
    assert "density/number" in by_number.attrs["chunk_phi"]
    assert "density/mass" in by_mass.attrs["chunk_phi"]
    sm = by_mass.packing_fraction.values.sum(axis=(1, 2))
    sn = by_number.packing_fraction.values.sum(axis=(1, 2))
    assert np.abs(sn / sm - 1).max() < 0.01 and not np.allclose(sn, sm, rtol=1e-6)


def test_a_cut_atom_line_inside_a_frame_is_named(tmp_path):
    """A line cut in the middle of a frame with nothing glued to it (the header scan
    counts lines, not values): reading the frames names that frame in one line."""
    from heapflow.analysis.dumpset import DumpSeries

    a, b, c = _tiny(100), _tiny(200, 0.02), _tiny(300, 0.03)
    p = tmp_path / "d.dump"
    cut = b.replace("1 0.02 0.002 0.001 0 0.001\n", "1 0.02 0.002\n")
    assert cut != b
    p.write_text(a + cut + c)
    ser = DumpSeries([p], dt=1e-5)
    assert len(ser) == 3 and not ser.damaged
    with pytest.raises(DataFileError, match=r"d.dump: frame 2 \(timestep 200\) has a cut "
                                            "atom line in the middle"):
        list(ser)
