"""LAMMPS dump reader: round trip, aliases, streaming, and one-line errors."""

import gzip

import numpy as np
import pytest

from heapflow.errors import DataFileError
from heapflow.io.dump import iter_dump, read_dump, write_dump

BOX = np.array([[0.0, 0.69], [0.0, 0.012], [0.0, 0.5]])


def _frame(rng, n, step, time=None):
    return {"timestep": step, "box": BOX, "time": time, "id": np.arange(1, n + 1),
            "x": rng.uniform(0, 0.69, n), "y": rng.uniform(0, 0.012, n),
            "z": rng.uniform(0, 0.5, n), "vx": rng.normal(size=n), "vy": rng.normal(size=n),
            "vz": rng.normal(size=n), "radius": rng.uniform(9e-4, 1.1e-3, n)}


def test_round_trip_is_exact(tmp_path):
    rng = np.random.default_rng(1)
    frames = [_frame(rng, 50, 100), _frame(rng, 60, 200, time=0.25)]
    path = write_dump(tmp_path / "run.dump", frames)
    got = read_dump(path)
    assert [f.timestep for f in got] == [100, 200]
    assert got[0].time is None and got[1].time == 0.25
    for f, ref in zip(got, frames, strict=True):
        assert f.n == len(ref["id"])
        np.testing.assert_array_equal(f["id"], ref["id"])
        np.testing.assert_array_equal(f.position[:, 2], ref["z"])
        np.testing.assert_array_equal(f["radius"], ref["radius"])
        np.testing.assert_array_equal(f.velocity[:, 0], ref["vx"])
        np.testing.assert_array_equal(f.box, BOX)


def test_scaled_coordinates_and_diameter_column(tmp_path):
    text = ("ITEM: TIMESTEP\n5\nITEM: NUMBER OF ATOMS\n2\nITEM: BOX BOUNDS pp pp ff\n"
            "0 2\n0 0.5\n1 3\nITEM: ATOMS id type xs ys zs vx diameter\n"
            "1 1 0.25 0.5 0.5 1.5 0.002\n2 1 1.0 0.0 0.0 -1 0.004\n")
    p = tmp_path / "dump.scaled"
    p.write_text(text)
    (f,) = read_dump(p)
    np.testing.assert_allclose(f["x"], [0.5, 2.0])
    np.testing.assert_allclose(f["z"], [2.0, 1.0])
    np.testing.assert_allclose(f["radius"], [0.001, 0.002])
    np.testing.assert_allclose(f.velocity[:, 1], 0.0)  # vy missing -> zero


def test_gzip_dump(tmp_path):
    rng = np.random.default_rng(2)
    plain = write_dump(tmp_path / "a.dump", [_frame(rng, 10, 1)])
    gz = tmp_path / "a.dump.gz"
    gz.write_bytes(gzip.compress(plain.read_bytes()))
    np.testing.assert_array_equal(read_dump(gz)[0]["x"], read_dump(plain)[0]["x"])


def test_streaming_yields_good_frames_before_a_bad_one(tmp_path):
    rng = np.random.default_rng(3)
    p = write_dump(tmp_path / "s.dump", [_frame(rng, 5, 1), _frame(rng, 5, 2)])
    lines = p.read_text().splitlines(keepends=True)
    p.write_text("".join(lines[:-2]))  # cut the last two atom lines of frame 2
    it = iter_dump(p)
    assert next(it).timestep == 1
    with pytest.raises(DataFileError, match=r"truncated: timestep 2 declares 5 atoms"):
        next(it)


def test_missing_columns_named(tmp_path):
    p = tmp_path / "m.dump"
    p.write_text("ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n1\nITEM: BOX BOUNDS pp pp ff\n"
                 "0 1\n0 1\n0 1\nITEM: ATOMS id type x y z\n1 1 0.1 0.2 0.3\n")
    with pytest.raises(DataFileError) as exc:
        read_dump(p)
    msg = str(exc.value)
    assert str(p) in msg and "missing column(s) vx, radius" in msg and "line 9" in msg
    assert "\n" not in msg


@pytest.mark.parametrize(
    "body, match",
    [
        ("ITEM: TIMESTEP\nabc\n", "TIMESTEP: expected an integer"),
        ("HELLO\n", "expected an 'ITEM:' header"),
        ("ITEM: TIMESTEP\n1\nITEM: NUMBER OF ATOMS\n1\nITEM: BOX BOUNDS pp pp ff\n0 1\n0 1\n"
         "0 1\nITEM: ATOMS id x y z vx radius\n1 0.1 0.2 zz 0 0.001\n", "line 10: not a number"),
        ("ITEM: TIMESTEP\n1\nITEM: NUMBER OF ATOMS\n1\nITEM: BOX BOUNDS pp pp ff\n0 1\n0 1\n"
         "0 1\nITEM: ATOMS id x y z vx radius\n1 0.1 0.2\n", "line 10: expected 6 values"),
        ("ITEM: TIMESTEP\n1\nITEM: NUMBER OF ATOMS\n", "truncated: file ends after line 3"),
        ("", "no frames"),
    ],
)
def test_malformed_files(tmp_path, body, match):
    p = tmp_path / "bad.dump"
    p.write_text(body)
    with pytest.raises(DataFileError, match=match):
        read_dump(p)


def test_missing_file(tmp_path):
    with pytest.raises(DataFileError, match="dump file not found"):
        read_dump(tmp_path / "nope.dump")


def test_scan_finds_headers_and_dumps_by_content(tmp_path):
    """scan_dump reads the frame headers without parsing atoms and names a missing column
    with its line; looks_like_dump knows a dump (gzipped or not) by its first line."""
    import gzip

    from heapflow.io.dump import looks_like_dump, scan_dump

    frame = ("ITEM: TIME\n{t}\nITEM: TIMESTEP\n{s}\nITEM: NUMBER OF ATOMS\n2\n"
             "ITEM: BOX BOUNDS ff ff ff\n0 1\n0 1\n0 1\n"
             "ITEM: ATOMS id type xs ys zs vx diameter\n1 1 0.1 0.2 0.3 0 0.002\n"
             "2 1 0.4 0.5 0.6 0 0.002\n")
    p = tmp_path / "d.any"
    p.write_text(frame.format(t=0.5, s=200) + frame.format(t=0.25, s=100))
    hs = scan_dump(p)
    assert [(h.index, h.timestep, h.time, h.n) for h in hs] == [(0, 200, 0.5, 2),
                                                                 (1, 100, 0.25, 2)]
    g = tmp_path / "frame_7.gz"
    with gzip.open(g, "wt") as fh:
        fh.write(frame.format(t=0.1, s=7))
    assert looks_like_dump(p) and looks_like_dump(g)
    (tmp_path / "notes.txt").write_text("ITEM list\n")
    assert not looks_like_dump(tmp_path / "notes.txt") and not looks_like_dump(tmp_path)
    bad = tmp_path / "bad"
    bad.write_text(frame.format(t=0.0, s=0).replace(" vx", " vz"))
    with pytest.raises(DataFileError, match=r"bad: line 11: timestep 0: missing column\(s\) vx"):
        scan_dump(bad)
    cut = tmp_path / "cut"
    cut.write_text(frame.format(t=0.0, s=0)[:-30])
    with pytest.raises(DataFileError, match="truncated: timestep 0 declares 2 atoms"):
        scan_dump(cut)
