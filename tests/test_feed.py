import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import quad

from heapflow.errors import ConfigError, DataFileError
from heapflow.feed import (
    PeriodicFeed,
    constant_feed,
    feed_from_csv,
    piecewise_constant_feed,
    step_feed,
)


def test_step_with_ramp_rate_and_volume():
    f = step_feed(11e-4, 35e-4, t_change=1.0, ramp=0.2)
    assert f.rate(0.0) == pytest.approx(11e-4)
    assert f.rate(1.1) == pytest.approx(23e-4)
    assert f.rate(5.0) == pytest.approx(35e-4)
    # exact integral across the ramp
    expected = 11e-4 * 1.0 + 0.5 * (11e-4 + 35e-4) * 0.2 + 35e-4 * 0.8
    assert f.volume(0.0, 2.0) == pytest.approx(expected, rel=1e-14)
    assert f.initial_rate == 11e-4 and f.final_rate == 35e-4
    np.testing.assert_allclose(f.change_times(), [1.0])


def test_instant_step_is_right_continuous():
    f = step_feed(1.0, 2.0, t_change=0.0, ramp=0.0)
    assert f.rate(-1e-12) == 1.0
    assert f.rate(0.0) == 2.0
    assert f.volume(-1.0, 1.0) == pytest.approx(3.0)


def test_constant_feed_volume_is_linear():
    f = constant_feed(5e-4)
    assert f.volume(-3.0, 7.0) == pytest.approx(5e-3)


def _check_volume_matches_quadrature(f, t0, t1, breaks):
    num, _ = quad(lambda s: f.rate(s), t0, t1, points=breaks, limit=500)
    assert f.volume(t0, t1) == pytest.approx(num, rel=1e-9, abs=1e-15)


@settings(max_examples=60, deadline=None)
@given(
    t0=st.floats(-3, 3), span=st.floats(0, 6),
    period=st.floats(0.5, 3), duty=st.floats(0.2, 0.8), ramp_frac=st.floats(0, 0.9),
)
def test_periodic_feed_volume_is_the_integral_of_rate(t0, span, period, duty, ramp_frac):
    ramp = ramp_frac * min(duty, 1 - duty) * period
    f = PeriodicFeed(3e-3, 1e-3, period, duty, t_start=0.0, ramp=ramp)
    breaks = sorted({float(b) for b in f.change_times(t_end=12)} | {0.0})
    breaks += [b + ramp for b in breaks]
    breaks = [b for b in breaks if t0 < b < t0 + span]
    _check_volume_matches_quadrature(f, t0, t0 + span, breaks or None)


def test_periodic_mean_rate():
    f = PeriodicFeed(3.0, 1.0, period=2.0, duty=0.25)
    assert f.final_rate == pytest.approx(1.5)
    assert f.volume(0, 20) == pytest.approx(30.0)
    assert f.rate(0.1) == 3.0 and f.rate(0.6) == 1.0 and f.rate(-1) == 1.0


def test_piecewise_constant_table():
    f = piecewise_constant_feed([0, 2, 5], [1.0, 3.0, 2.0])
    assert f.rate(1.0) == 1.0 and f.rate(3.0) == 3.0 and f.rate(9.0) == 2.0
    assert f.volume(0, 6) == pytest.approx(2 * 1 + 3 * 3 + 1 * 2)


def test_csv_table_with_units(tmp_path):
    p = tmp_path / "feed.csv"
    p.write_text("time,rate\n0,11\n1,11\n1.2,35\n5,35\n")
    f = feed_from_csv(p, time_unit="s", rate_unit="cm^2/s")
    assert f.rate(1.1) == pytest.approx(23e-4)
    g = feed_from_csv(p, rate_unit="cm^2/s", interpolation="previous")
    assert g.rate(1.1) == pytest.approx(11e-4)


def test_csv_errors_name_the_file(tmp_path):
    with pytest.raises(DataFileError, match="nofile.csv"):
        feed_from_csv(tmp_path / "nofile.csv")
    p = tmp_path / "bad.csv"
    p.write_text("t,q\n0,1\n1,abc\n")
    with pytest.raises(DataFileError, match=r"bad.csv:3"):
        feed_from_csv(p)


def test_invalid_schedules():
    with pytest.raises(ConfigError):
        step_feed(1.0, 2.0, ramp=-1)
    with pytest.raises(ConfigError):
        PeriodicFeed(1.0, 2.0, period=1.0, duty=1.5)
    with pytest.raises(ConfigError):
        piecewise_constant_feed([0, 1, 0.5], [1, 2, 3])


def test_a_denormal_ramp_gives_finite_volumes():
    """A ramp so short that its slope overflows (hypothesis found 2.2e-313 s) still gives
    the volume of a jump, not NaN."""
    f = PeriodicFeed(3e-3, 1e-3, 1.0, 0.5, t_start=0.0, ramp=2.2e-313)
    assert f.volume(0.0, 2.0) == pytest.approx(4e-3, rel=1e-12)
    assert np.all(np.isfinite(f.antiderivative(np.array([0.0, 1e-313, 0.25, 0.75]))))
