"""Wedge front x_f(t): where |h~| first falls below d/2 scanning downstream."""

import numpy as np
import pytest
from scipy.optimize import brentq

from heapflow.analysis.front import front_position, wall_arrival_time
from heapflow.analysis.synthetic import SyntheticHeap

W = 0.69
X = 0.0025 + 0.005 * np.arange(138)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_straight_wedge_front_is_exact(sign):
    # h~ = sign * dtan * (x_w - x) ahead of the wedge tip x_w, zero beyond
    dtan, d = 0.04, 0.002
    x_w = np.array([0.1234, 0.3, 0.5111])
    hd = sign * dtan * np.clip(x_w[:, None] - X[None, :], 0, None)
    xf = front_position(hd, X, d / 2, W)
    np.testing.assert_allclose(xf, x_w - (d / 2) / dtan, atol=1e-12)


def test_no_wedge_yet_and_front_at_the_wall():
    hd = np.zeros((3, X.size))
    hd[1] = 0.01  # deviated everywhere: the front has reached the endwall
    hd[2, :40] = 0.01
    hd[2, 10] = np.nan  # a missing bin does not end the wedge
    xf = front_position(hd, X, 0.001, W)
    assert np.isnan(xf[0]) and xf[1] == W
    assert X[39] < xf[2] <= X[40]
    assert wall_arrival_time([0, 1, 2], xf, W) == 1.0
    assert np.isnan(wall_arrival_time([0, 1], [0.1, 0.2], W))


def test_similarity_solution_front_matches_the_d_over_2_crossing():
    heap = SyntheticHeap()
    d = 0.002
    times = np.array([0.3, 0.8, 1.5, 2.5, 3.5])
    _, hd = heap.deviations(X, times)
    xf = front_position(hd, X, d / 2, W)
    for t, got in zip(times, xf, strict=True):
        exact = brentq(lambda x, t=t: heap.deviations(np.array([x]), [t])[1][0, 0] - d / 2,
                       1e-6, float(heap.front(t)) - 1e-9)
        # linear interpolation on 5 mm bins of a smooth profile: well under a bin
        assert got == pytest.approx(exact, abs=0.5e-3)
        assert got < heap.front(t)  # d/2 is reached behind the wedge tip
