"""Wedge model (Eqs. 1-2): propagation constant, front position, arrival time."""

import math

import numpy as np
import pytest

from heapflow.errors import ConfigError
from heapflow.model import front_position, wall_arrival_time, wedge_constant
from heapflow.model.wedge import wedge_surface_deviation


def test_propagation_constant_matches_eq2_for_fig3():
    c = wedge_constant(11e-4, 35e-4, 27.9, 29.7)
    expected = 2 * (35e-4 - 11e-4) / (math.tan(math.radians(29.7)) - math.tan(math.radians(27.9)))
    assert c == pytest.approx(expected, rel=1e-14)
    assert wall_arrival_time(0.69, c) == pytest.approx(0.69**2 / expected, rel=1e-14)
    # Fig. 3: the front is close to, but not yet at, the endwall at t = 3.8 s
    assert 3.8 < wall_arrival_time(0.69, c) < 4.5


def test_fast_to_slow_has_the_same_constant_as_the_mirror_transition():
    up = wedge_constant(11e-4, 35e-4, 27.9, 29.7)
    down = wedge_constant(35e-4, 11e-4, 29.7, 27.9)
    assert down == pytest.approx(up, rel=1e-14)
    assert down > 0


def test_wedge_area_equals_extra_feed_volume_eq1():
    """Eq. 1: the triangle (1/2) x_f^2 (tan a_w - tan a_1) holds exactly (q2 - q1) t."""
    q1, q2, a1, aw, width = 26e-4, 11e-4, 32.3, 31.4, 0.65
    c = wedge_constant(q1, q2, a1, aw)
    x = np.linspace(0.0, width, 200001)
    for t in (0.3, 1.5, 0.9 * wall_arrival_time(width, c)):
        h = wedge_surface_deviation(x, t, c, width, a1, aw)
        assert np.trapezoid(h, x) == pytest.approx((q2 - q1) * t, rel=1e-6)


def test_front_advances_as_sqrt_t_until_the_wall():
    c, width = 0.1, 0.5
    tw = wall_arrival_time(width, c)
    t = np.array([0.0, 0.1, 0.4, 1.6, tw, 2 * tw])
    xf = front_position(t, c, width)
    assert xf[0] == 0.0
    assert xf[2] / xf[1] == pytest.approx(2.0)
    assert xf[3] / xf[2] == pytest.approx(2.0)
    assert xf[4] == pytest.approx(width)
    assert xf[5] == width
    assert front_position(-1.0, c, width) == 0.0


@pytest.mark.parametrize(
    "args,pattern",
    [
        ((11e-4, 11e-4, 27.9, 29.7), "q1 equals q2"),
        ((11e-4, 35e-4, 29.7, 29.7), "tan\\(alpha_w\\) equals"),
        ((11e-4, 35e-4, 29.7, 27.9), "sign"),
        ((35e-4, 11e-4, 27.9, 29.7), "sign"),
    ],
)
def test_bad_inputs_are_one_line_errors(args, pattern):
    with pytest.raises(ConfigError, match=pattern) as info:
        wedge_constant(*args)
    assert "\n" not in str(info.value)
