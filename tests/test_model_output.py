"""Model output helpers: mean slope, measured-style front, feed clock, the figure."""

import math

import numpy as np
import pytest

from heapflow.config import StepFeedConfig
from heapflow.feed import step_feed
from heapflow.model import solve
from heapflow.model.output import front_from_profile, least_squares_slope, mean_slope_deg

KW = dict(width=0.69, alpha1=27.9, alpha_w=29.7, A=0.028, B=-0.015)


def test_least_squares_slope_and_mean_angle_of_a_tilted_profile():
    x = np.linspace(0.0, 0.69, 138)
    assert least_squares_slope(x, 0.3 - 0.1 * x) == pytest.approx(-0.1)
    # h~ = (W - x) dtan (the triangle wedge at t_w) turns alpha_1 into alpha_w exactly
    dtan = math.tan(math.radians(29.7)) - math.tan(math.radians(27.9))
    a = mean_slope_deg(x, (0.69 - x) * dtan, math.tan(math.radians(27.9)))
    assert float(a) == pytest.approx(29.7, abs=1e-12)
    # fitting only beyond x_min ignores a bump inside the feed zone
    bump = np.where(x < 0.03, 0.01, 0.0)
    assert float(mean_slope_deg(x, bump, 0.5, x_min=0.03)) == pytest.approx(
        math.degrees(math.atan(0.5)))
    assert float(mean_slope_deg(x, bump, 0.5)) > math.degrees(math.atan(0.5))


def test_front_from_profile_interpolates_the_threshold_crossing():
    x = np.array([0.0, 0.1, 0.2, 0.3])
    h = np.array([[3e-3, 2e-3, 0.5e-3, 0.0], [2e-3] * 4, [0.0] * 4])
    xf = front_from_profile(x, h, 1e-3, 0.35)
    assert xf[0] == pytest.approx(0.1 + 0.1 * (1e-3 / 1.5e-3))
    assert xf[1] == 0.35 and xf[2] == 0.0


def test_slope_fit_beyond_feed_zone_changes_the_fit_but_not_the_profiles():
    full = solve("moving-front", feed=(11e-4, 35e-4), times=[2.0, 8.0], **KW)
    part = solve("moving-front", feed=(11e-4, 35e-4), times=[2.0, 8.0],
                 slope_fit="beyond-feed-zone", feed_zone_width=0.1, **KW)
    np.testing.assert_array_equal(full.h_dev.values, part.h_dev.values)
    x = full.x.values
    sel = x >= 0.1
    expected = mean_slope_deg(x[sel], full.h_dev.values[:, sel], math.tan(math.radians(27.9)))
    np.testing.assert_allclose(part.mean_slope.values, expected, rtol=1e-13)
    assert np.all(np.abs(part.mean_slope.values - full.mean_slope.values) > 1e-3)


def test_times_follow_the_feed_clock_and_a_ramp_becomes_its_midpoint():
    feed = step_feed(11e-4, 35e-4, t_change=1.0, ramp=0.2)
    ds = solve("moving-front", feed=feed, times=[0.5, 1.05, 3.1], **KW)
    ref = solve("moving-front", feed=(11e-4, 35e-4), times=[2.0], **KW)
    assert ds.attrs["t_step"] == pytest.approx(1.1)
    assert np.all(ds.h_dev.values[:2] == 0.0) and np.all(ds.q_dev.values[:2] == 0.0)
    np.testing.assert_allclose(ds.h_dev.values[2], ref.h_dev.values[0], rtol=1e-9,
                               atol=1e-15)
    # a [feed] config section is accepted as well
    cfg = StepFeedConfig(q1="11 cm^2/s", q2="35 cm^2/s")
    np.testing.assert_array_equal(
        solve("moving-front", feed=cfg, times=[2.0], **KW).h_dev.values, ref.h_dev.values)


def test_figure_has_the_four_fig3_panels_with_labels():
    from heapflow.report.model_figures import plot_transition

    ds = solve("moving-front", feed=(11e-4, 35e-4), **KW)
    fig = plot_transition(ds, measured=ds.isel(t=[1, 3]))
    axes = fig.get_axes()
    assert len(axes) == 4
    for ax in axes:
        assert ax.get_xlabel() in ("x (m)", "t (s)")
        assert ax.get_ylabel()
        assert ax.get_legend() is not None
    labels = [t.get_text() for t in axes[0].get_legend().get_texts()]
    assert "t = 0.25 s" in labels and "t = 9.8 s" in labels
    # panel (a) is normalised: q~/q~2 starts near 1 at the feed
    line = axes[0].get_lines()[0]
    assert line.get_ydata()[0] == pytest.approx(1.0, abs=0.05)
