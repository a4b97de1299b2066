"""Front-free Fickian model against its Fourier series, and the nonlinear surface model."""

import math

import numpy as np
import pytest

from heapflow.feed import PeriodicFeed, constant_feed, piecewise_constant_feed
from heapflow.model import (
    LinearFluxLaw,
    Numerics,
    PolynomialFluxLaw,
    TableFluxLaw,
    solve,
    steady_mean_slope,
)
from heapflow.model.grid import Grid
from heapflow.model.series import fickian_cumulative_flux, fickian_series

W, A, B, Q1, Q2, A1, AW = 0.69, 0.028, -0.015, 11e-4, 35e-4, 27.9, 29.7
DQ = Q2 - Q1
H_SCALE = W * (math.tan(math.radians(AW)) - math.tan(math.radians(A1)))
TIMES = np.array([0.25, 0.75, 2.0, 3.8, 6.5, 9.8])


def _exact_fickian(nx, times, dq=DQ):
    g = Grid(W, nx)
    # 400 terms: the q~ series decays like exp(-A k_n^2 t), the Q series like n^-3
    q = np.array([g.centre_values(fickian_series(g.nodes, t, W, A, dq, 400)[0])
                  for t in times])
    h = np.array([g.bin_means_from_cum(fickian_cumulative_flux(g.nodes, t, W, A, dq, 400))
                  for t in times])
    return q, h


def test_series_solution_satisfies_fick_law_and_mass_balance():
    """The reference itself: q~ = -A dh~/dx (Eq. 3) and the heap area grows as q~2 t."""
    x = np.linspace(0.0, W, 801)
    q, h = fickian_series(x, 2.0, W, A, DQ)
    assert np.abs(-A * np.gradient(h, x) - q)[5:-5].max() < 1e-4 * DQ
    assert np.trapezoid(h, x) == pytest.approx(DQ * 2.0, rel=1e-6)


@pytest.mark.parametrize("q1,q2", [(Q1, Q2), (Q2, Q1)])
def test_fickian_matches_its_series_solution(q1, q2):
    ds = solve("fickian", width=W, feed=(q1, q2), alpha1=A1, A=A, times=TIMES)
    q_ex, h_ex = _exact_fickian(ds.sizes["x"], TIMES, q2 - q1)
    dq = abs(q2 - q1)
    assert np.abs(ds.q_dev.values - q_ex).max() / dq < 1e-4
    assert np.abs(ds.h_dev.values - h_ex).max() / H_SCALE < 1e-4
    area = (ds.h_dev.sum("x") * W / ds.sizes["x"]).values
    assert np.all(np.abs(area / ((q2 - q1) * TIMES) - 1) < 1e-8)


def test_fickian_late_mean_slope_is_tan_alpha1_plus_half_dq_over_a():
    ds = solve("fickian", width=W, feed=(Q1, Q2), alpha1=A1, A=A, times=[60.0])
    predicted = math.degrees(math.atan(math.tan(math.radians(A1)) + DQ / (2 * A)))
    assert float(ds.mean_slope[0]) == pytest.approx(predicted, abs=1e-4)


def test_nonlinear_with_linear_law_and_a_step_reduces_to_fickian():
    """Two different discretisations (q-form Crank-Nicolson, h-form finite volumes + BDF)
    of the same equation: they agree to their own accuracy."""
    fick = solve("fickian", width=W, feed=(Q1, Q2), alpha1=A1, A=A, times=TIMES)
    nonl = solve("nonlinear", width=W, feed=(Q1, Q2), A=A, B=B, times=TIMES,
                 numerics=Numerics(rtol=1e-9))
    assert np.abs(nonl.q_dev.values - fick.q_dev.values).max() / DQ < 1e-4
    assert np.abs(nonl.h_dev.values - fick.h_dev.values).max() / H_SCALE < 1e-4
    # the mean slopes differ only by the reference slope: alpha_1 vs F^-1 of q1
    d_fick = np.tan(np.radians(fick.mean_slope.values)) - math.tan(math.radians(A1))
    d_nonl = (np.tan(np.radians(nonl.mean_slope.values))
              - (Q1 / 2 - B) / A)
    np.testing.assert_allclose(d_nonl, d_fick, atol=1e-5)


@pytest.mark.parametrize(
    "law",
    [LinearFluxLaw(A, B), TableFluxLaw((0.45, 0.55, 0.65, 0.75),
                                       (0.0004, 0.0020, 0.0050, 0.0100))],
)
def test_constant_feed_rises_uniformly_at_q_over_w(law):
    q = 20e-4
    ds = solve("nonlinear", width=W, feed=constant_feed(q), flux_law=law, times=[1.0, 5.0])
    # h~ is measured from the steady trajectory h(x, 0) + (q / W) t: it must stay zero
    assert np.abs(ds.h_dev.values).max() < 1e-10
    assert np.abs(ds.q_dev.values).max() < 1e-12
    np.testing.assert_allclose(ds.flux.values[0], q * (1 - ds.x.values / W), atol=1e-12)


def test_nonlinear_reaches_the_steady_slope_predicted_from_a_and_b():
    ds = solve("nonlinear", width=W, feed=(Q1, Q2), A=A, B=B, times=[0.0, 60.0, 70.0])
    tan0, tan_end = np.tan(np.radians(ds.mean_slope.values[[0, -1]]))
    assert tan0 == pytest.approx((Q1 / 2 - B) / A, abs=1e-9)
    assert tan_end == pytest.approx((Q2 / 2 - B) / A, abs=1e-6)
    # and in the new steady state the whole surface rises at q2 / W
    rise = (ds.h_dev.values[2] - ds.h_dev.values[1]) / 10.0 + Q1 / W
    assert np.abs(rise / (Q2 / W) - 1).max() < 1e-5


def test_steady_mean_slope_of_nonlinear_laws():
    lin = LinearFluxLaw(A, B)
    assert steady_mean_slope(lin, Q1, W) == pytest.approx((Q1 / 2 - B) / A, rel=1e-12)
    assert steady_mean_slope(PolynomialFluxLaw((B, A)), Q2, W) == pytest.approx(
        (Q2 / 2 - B) / A, rel=1e-10)
    # a strongly nonlinear (cubic) law: compare with an integral parametrised by the slope
    # s, which needs no inversion, and check it is not F^-1 of the mean flux
    k, m, s0 = 1.0, 1e-3, 0.5
    cubic = PolynomialFluxLaw((-k * s0**3 - m * s0, 3 * k * s0**2 + m, -3 * k * s0, k))
    s_mean = steady_mean_slope(cubic, Q2, W)
    s = np.linspace(float(cubic.inverse(0.0)[0]), float(cubic.inverse(Q2)[0]), 400001)
    q = k * (s - s0) ** 3 + m * (s - s0)
    x = W * (1 - q / Q2)
    weight = 6 * x * (W - x) / W**3
    s_ref = np.trapezoid(weight * s * (-np.gradient(x, s)), s)
    assert s_mean == pytest.approx(s_ref, rel=1e-7)
    assert abs(s_mean - float(cubic.inverse(Q2 / 2)[0])) > 1e-3


def test_nonlinear_handles_several_steps_and_periodic_feed_with_mass_balance():
    times = np.array([0.5, 2.0, 4.0, 6.0])
    for feed in (piecewise_constant_feed([0.0, 1.0, 3.0], [Q1, Q2, 20e-4]),
                 PeriodicFeed(Q2, Q1, period=2.0, duty=0.5)):
        ds = solve("nonlinear", width=W, feed=feed, A=A, B=B, times=times, nx=69)
        fed = np.array([feed.volume(0.0, t) for t in times]) - feed.initial_rate * times
        area = (ds.h_dev.sum("x") * W / ds.sizes["x"]).values
        np.testing.assert_allclose(area, fed, rtol=1e-8, atol=1e-14)
        assert np.isnan(ds.attrs["t_wall"])  # no single step: no wedge constant
        assert np.abs(ds.q_dev.values).max() > 1e-4  # the feed changes really did something


def test_moving_front_and_fickian_need_a_single_step():
    from heapflow.errors import ConfigError

    feed = piecewise_constant_feed([0.0, 1.0, 3.0], [Q1, Q2, Q1])
    with pytest.raises(ConfigError, match="single step"):
        solve("moving-front", width=W, feed=feed, alpha1=A1, alpha_w=AW, A=A)
    with pytest.raises(ConfigError, match="q1 equals q2"):
        solve("fickian", width=W, feed=constant_feed(Q1), alpha1=A1, A=A)
