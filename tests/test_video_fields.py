"""Binning to 5 mm and 0.1 s, feed-change detection, averaging of repeated experiments."""

import numpy as np
import pytest

from heapflow.errors import HeapflowError
from heapflow.video.calibration import ROI, Calibration
from heapflow.video.fields import (
    SurfaceTrack,
    average_experiments,
    bin_columns,
    bin_time,
    detect_feed_change,
    track_surface,
    x_bins,
)
from heapflow.video.frames import open_frames
from heapflow.video.render import write_frames


def test_bin_columns_means_and_minimum_count():
    cal = Calibration(0.001, (0.0, 100.0))  # 1 mm/px, x = column, z = 100 - row (mm)
    xc = x_bins(cal, ROI(0, 0, 20, 100), 0.005)
    np.testing.assert_allclose(xc, [0.0025, 0.0075, 0.0125, 0.0175])
    cols = np.arange(20, dtype=float)
    rows = 100.0 - (10.0 + cols)  # z = 10 mm + x
    rows[5:9] = np.nan  # bin 1 keeps a single column
    for stat in ("median", "mean"):
        h = bin_columns(rows, cols, cal, xc, 0.005, min_count=3, statistic=stat)
        assert h[0] == pytest.approx(0.010 + 0.002)
        assert np.isnan(h[1])
        assert h[2] == pytest.approx(0.010 + 0.012)
    # a grain 30 mm above the heap in one column of bin 2 moves the mean, not the median
    rows[11] -= 30.0
    med = bin_columns(rows, cols, cal, xc, 0.005, min_count=3)
    mean = bin_columns(rows, cols, cal, xc, 0.005, min_count=3, statistic="mean")
    assert abs(med[2] - 0.022) < 0.0011 and mean[2] == pytest.approx(0.022 + 0.006)
    with pytest.raises(HeapflowError, match="median or mean"):
        bin_columns(rows, cols, cal, xc, 0.005, 3, statistic="mode")


def _track(fps, n, nx=3, t0=2.0, missing=()):
    t = np.arange(n) / fps
    h = np.empty((n, nx))
    for j in range(nx):
        h[:, j] = 0.1 + 0.001 * j + 0.004 * t + 0.006 * np.sqrt(np.clip(t - t0, 0, None))
    h[list(missing)] = np.nan
    return SurfaceTrack("v.mp4", fps, (np.arange(nx) + 0.5) * 0.005, h, list(missing))


def test_bin_time_windows_centred_on_the_feed_change():
    tr = _track(60.0, 360, t0=2.0)
    t, h, n = bin_time(tr, t0=2.0, window=0.1)
    assert np.any(np.isclose(t, 0.0))  # h(x, 0) is measured
    np.testing.assert_allclose(np.diff(t), 0.1)
    assert t[0] >= -2.0 + 0.05 - 1e-9 and t[-1] <= 6.0 - 2.0 - 0.05 + 1e-9
    assert np.all(n == 6)
    # each value is the mean of the six frames of its window
    tf = np.arange(360) / 60.0 - 2.0
    k = int(np.argmin(np.abs(t - 1.0)))
    sel = (tf >= t[k] - 0.05 - 1e-9) & (tf < t[k] + 0.05 - 1e-9)  # [t - w/2, t + w/2)
    assert sel.sum() == 6
    assert h[k, 1] == pytest.approx(tr.height[sel, 1].mean())


def test_missing_frames_are_not_filled():
    miss = list(range(117, 123)) + [196, 197]  # one whole window, and 2 of 6 of another
    tr = _track(60.0, 360, missing=miss)
    t, h, n = bin_time(tr, t0=2.0, window=0.1)
    k_all = int(np.argmin(np.abs(t - 0.0)))
    assert np.isnan(h[k_all]).all()
    assert np.isfinite(h[k_all - 1]).all() and np.isfinite(h[k_all + 1]).all()
    k_part = int(np.argmin(np.abs(t - 1.3)))
    assert np.all(n[k_part] == 4) and np.isfinite(h[k_part]).all()
    assert "8 missing (frame 117, 118" in tr.summary()


def test_detect_feed_change_from_the_surface_rise():
    for t0 in (1.3, 2.75):
        tr = _track(60.0, 300, t0=t0)
        rng = np.random.default_rng(0)
        tr.height += rng.normal(0, 2e-4, tr.height.shape)
        assert detect_feed_change(tr) == pytest.approx(t0, abs=0.05)
    steady = SurfaceTrack("s.mp4", 60.0, np.array([0.0025]),
                          (0.1 + 0.004 * np.arange(300) / 60.0)[:, None]
                          + np.random.default_rng(1).normal(0, 2e-4, (300, 1)))
    with pytest.raises(HeapflowError, match=r"s\.mp4: no feed change found"):
        detect_feed_change(steady)


def test_average_experiments_on_the_union_grid():
    x = (np.arange(3) + 0.5) * 0.005
    t_a = np.round(np.arange(-2, 11) * 0.1, 10)
    t_b = np.round(np.arange(0, 14) * 0.1, 10)
    h_a = np.ones((t_a.size, 3))
    h_b = 3 * np.ones((t_b.size, 3))
    h_b[5, 1] = np.nan
    t, xx, mean, std, n = average_experiments([(t_a, x, h_a), (t_b, x[1:], h_b[:, 1:])])
    np.testing.assert_allclose(t, np.arange(-2, 14) * 0.1, atol=1e-12)
    np.testing.assert_allclose(xx, x)
    i = int(np.argmin(np.abs(t - 0.3)))
    assert mean[i, 1] == pytest.approx(2.0) and n[i, 1] == 2
    assert std[i, 1] == pytest.approx(np.std([1, 3], ddof=1))
    assert mean[i, 0] == pytest.approx(1.0) and n[i, 0] == 1 and np.isnan(std[i, 0])
    j = int(np.argmin(np.abs(t - 0.5)))
    assert mean[j, 1] == pytest.approx(1.0) and n[j, 1] == 1  # the NaN is not averaged
    k = int(np.argmin(np.abs(t - 1.2)))
    assert np.isnan(mean[k, 0]) and mean[k, 1] == pytest.approx(3.0)


def test_frames_without_surface_are_reported_and_all_blank_is_an_error(tmp_path):
    def frames(blank):
        for i in range(10):
            f = np.full((40, 60, 3), 10, np.uint8)
            if i not in blank:
                f[15:] = 200
            yield f

    cal = Calibration(0.001, (0.0, 39.0))
    p = tmp_path / "some.mp4"
    write_frames(p, frames({3, 4}), fps=10, size=(60, 40))
    tr = track_surface(open_frames(p), cal)
    assert tr.no_surface == [3, 4]
    assert np.isnan(tr.height[[3, 4]]).all() and np.isfinite(tr.height[[0, 5, 9]]).all()
    np.testing.assert_allclose(tr.height[0], 0.001 * (39 - 14.5), atol=3e-4)
    assert "2 without a surface (frame 3, 4)" in tr.summary()
    q = tmp_path / "blank.mp4"
    write_frames(q, frames(set(range(10))), fps=10, size=(60, 40))
    with pytest.raises(HeapflowError, match=r"blank\.mp4: no frame has a detectable "
                                            r"surface \(first: frame 0\)"):
        track_surface(open_frames(q), cal)


def test_tilt_is_corrected_on_the_surface_points():
    from heapflow.video.surface import SurfaceFinder

    theta, s = 2.0, 0.0007  # camera rotated by 2 degrees, 0.7 mm/px
    origin = (10.0, 150.0)
    cal = Calibration(s, origin, tilt=theta)
    cols = np.arange(400)
    # a level surface at z = 60 mm appears tilted: its pixel row changes along the image
    x_true = np.linspace(-0.01, 0.3, 2000)
    c_line, r_line = cal.to_pixel(x_true, np.full_like(x_true, 0.060))
    edge = np.interp(cols, c_line, r_line)
    assert np.ptp(edge) > 10  # more than 10 px of tilt across the image
    r = np.arange(200)[:, None]
    img = np.clip(np.rint(20 + 180 * np.clip(r + 0.5 - edge[None, :], 0, 1)), 0, 255)
    rows = SurfaceFinder(polarity="bright").find(img.astype(np.uint8))
    xc = x_bins(cal, ROI(0, 0, 400, 200), 0.005)
    h = bin_columns(rows, cols.astype(float), cal, xc, 0.005, min_count=4)
    ok = np.isfinite(h)
    assert ok.sum() > 40
    np.testing.assert_allclose(h[ok], 0.060, atol=0.2 * s)
    # without the tilt correction the same surface slopes by tan(2 deg)
    flat = bin_columns(rows, cols.astype(float), Calibration(s, origin), xc, 0.005, 4)
    assert np.nanmax(flat) - np.nanmin(flat) > 0.005
