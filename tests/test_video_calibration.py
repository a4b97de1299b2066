"""Calibration helpers: scale, origin, tilt, ROI, and their one-line errors."""

import math

import numpy as np
import pytest

from heapflow.errors import HeapflowError
from heapflow.video.calibration import (
    ROI,
    Calibration,
    check_point,
    parse_points,
    parse_scale,
    scale_from_points,
    scale_from_width,
    tilt_from_points,
)


def test_pixel_heap_round_trip_with_tilt():
    cal = Calibration(0.0007, (12.3, 480.7), tilt=2.5)
    rng = np.random.default_rng(1)
    c, r = rng.uniform(0, 1920, 50), rng.uniform(0, 1080, 50)
    x, z = cal.to_heap(c, r)
    c2, r2 = cal.to_pixel(x, z)
    np.testing.assert_allclose(c2, c, atol=1e-9)
    np.testing.assert_allclose(r2, r, atol=1e-9)
    x0, z0 = cal.to_heap(12.3, 480.7)
    assert x0 == pytest.approx(0.0) and z0 == pytest.approx(0.0)


def test_tilt_from_the_bottom_wall_levels_it():
    # a camera rotated by 1.7 degrees: the bottom wall runs up to the right in the image
    theta = 1.7
    p1 = (100.0, 900.0)
    p2 = (1800.0, 900.0 - 1700.0 * math.tan(math.radians(theta)))
    assert tilt_from_points(p1, p2) == pytest.approx(theta)
    assert tilt_from_points(p2, p1) == pytest.approx(theta)  # order does not matter
    cal = Calibration(0.001, p1, tilt=tilt_from_points(p1, p2))
    x, z = cal.to_heap(np.array([p1[0], p2[0]]), np.array([p1[1], p2[1]]))
    np.testing.assert_allclose(z, 0.0, atol=1e-12)
    assert x[1] == pytest.approx(0.001 * math.hypot(p2[0] - p1[0], p2[1] - p1[1]))


def test_scales():
    assert scale_from_points((0, 0), (300, 400), 0.35) == pytest.approx(0.35 / 500)
    assert scale_from_width(928.6, 0.65) == pytest.approx(0.65 / 928.6)
    assert parse_scale("0.7mm/px") == pytest.approx(7e-4)
    assert parse_scale("0.7 mm / pixel") == pytest.approx(7e-4)
    assert parse_scale(0.0007) == pytest.approx(7e-4)
    for bad in ("-1mm/px", "0.7 s/px", "fast"):
        with pytest.raises(HeapflowError, match="scale"):
            parse_scale(bad)
    with pytest.raises(HeapflowError, match="coincide"):
        scale_from_points((5, 5), (5, 5), 1.0)


def test_roi_and_origin_outside_the_image_are_named():
    ROI(0, 0, 1920, 1080).check(1920, 1080, "a.mp4")
    with pytest.raises(HeapflowError, match=r"roi: 0,0,2000,1080 is outside the 1920x1080 "
                                            r"image of a\.mp4"):
        ROI(0, 0, 2000, 1080).check(1920, 1080, "a.mp4")
    with pytest.raises(HeapflowError, match="empty"):
        ROI(10, 10, 5, 50).check(100, 100, "a.mp4")
    with pytest.raises(HeapflowError, match="origin: 2000,5 is outside"):
        Calibration(0.0007, (2000, 5)).check(1920, 1080, "a.mp4")
    with pytest.raises(HeapflowError, match="check the units"):
        Calibration(0.7, (0, 0)).check(1920, 1080, "a.mp4")
    with pytest.raises(HeapflowError, match="--points: point -3,7 is outside"):
        check_point((-3, 7), 100, 100, "--points", "a.mp4")
    assert ROI.parse("1, 2, 30, 40") == ROI(1, 2, 30, 40)
    with pytest.raises(HeapflowError, match="roi"):
        ROI.parse("1,2,3")
    with pytest.raises(HeapflowError, match="--level"):
        parse_points("1,2,x,4", "--level")
