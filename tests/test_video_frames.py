"""Streaming readers: videos and image folders, missing frames, bad files."""

import imageio.v3 as iio
import numpy as np
import pytest

from heapflow.errors import DataFileError, HeapflowError
from heapflow.video.calibration import ROI
from heapflow.video.frames import open_frames
from heapflow.video.render import write_frames


def _frames(n, h=48, w=64):
    for i in range(n):
        f = np.full((h, w, 3), 15, np.uint8)
        f[10 + i % 20 :] = 190
        yield f


def test_video_streams_all_frames_with_roi(tmp_path):
    p = tmp_path / "a.mp4"
    write_frames(p, _frames(12), fps=30, size=(64, 48))
    src = open_frames(p, roi=ROI(4, 2, 60, 46))
    assert (src.width, src.height, src.fps, src.n_frames) == (64, 48, 30.0, 12)
    got = list(src)
    assert [i for i, _ in got] == list(range(12))
    assert all(g.shape == (44, 56) and g.dtype == np.uint8 for _, g in got)
    # the particle edge moves down one row per frame (row 10 + i in the full frame)
    col = got[5][1][:, 20].astype(int)
    assert col[10 + 5 - 2 - 1] < 100 < col[10 + 5 - 2 + 1]
    assert src.missing == []


def test_image_folder_gap_is_a_missing_frame(tmp_path):
    d = tmp_path / "imgs"
    d.mkdir()
    frames = list(_frames(6))
    for k in (0, 1, 2, 4, 5):  # frame 3 was dropped
        iio.imwrite(d / f"cam_{k + 100:05d}.png", frames[k])
    src = open_frames(d, fps=60)
    got = list(src)
    assert [i for i, _ in got] == [0, 1, 2, 3, 4, 5]
    assert got[3][1] is None and src.missing == [3]
    assert got[4][1][20, 5] == frames[4][20, 5, 0]


def test_truncated_video_names_file_and_frame(tmp_path):
    p = tmp_path / "a.mp4"
    write_frames(p, (np.random.default_rng(i).integers(0, 255, (48, 64, 3), dtype=np.uint8)
                     for i in range(40)), fps=20, size=(64, 48))
    data = p.read_bytes()
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    src = open_frames(cut)
    with pytest.raises(DataFileError, match=r"cut\.mp4: frame \d+: the video is truncated"):
        for _ in src:
            pass


def test_unreadable_inputs(tmp_path):
    bad = tmp_path / "junk.mp4"
    bad.write_bytes(b"not a video at all" * 10)
    with pytest.raises(DataFileError, match=r"junk\.mp4: not a readable video"):
        open_frames(bad)
    with pytest.raises(DataFileError, match="file not found"):
        open_frames(tmp_path / "nothing.mp4")
    d = tmp_path / "imgs"
    d.mkdir()
    iio.imwrite(d / "f_000.png", np.zeros((20, 30), np.uint8))
    (d / "f_001.png").write_bytes(b"\x89PNG broken")
    src = open_frames(d)
    with pytest.raises(DataFileError, match=r"f_001\.png: frame 1: not a readable image"):
        list(src)
    iio.imwrite(d / "f_001.png", np.zeros((21, 30), np.uint8))
    with pytest.raises(DataFileError, match=r"f_001\.png: frame 1: size 30x21 differs"):
        list(open_frames(d))
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(DataFileError, match="no image files"):
        open_frames(empty)
    with pytest.raises(HeapflowError, match="roi: 0,0,40,20 is outside the 30x20 image"):
        open_frames(d / "f_000.png", roi=ROI(0, 0, 40, 20))
