"""Surface height, local slope over a 5 cm window, mean slope, flux, deviations."""

import numpy as np
import pytest

from heapflow.analysis.surface import (
    bulk_packing_fraction,
    flux,
    flux_deviation,
    local_slope,
    mean_slope,
    surface_deviation,
    surface_height,
)


def test_surface_height_half_bulk_crossing_interpolated():
    z = 0.001 + 0.002 * np.arange(10)
    phi = np.array([0.6, 0.6, 0.6, 0.6, 0.45, 0.15, 0.0, 0.0, 0.0, 0.0])
    # threshold 0.3 between z[4] (0.45) and z[5] (0.15): halfway
    assert surface_height(phi, z, 0.6) == pytest.approx(z[4] + 0.5 * 0.002)
    # a dilute stream above (the feed) stays below threshold and is ignored
    phi2 = phi.copy()
    phi2[8] = 0.1
    assert surface_height(phi2, z, 0.6) == pytest.approx(z[4] + 0.001)
    assert np.isnan(surface_height(np.zeros(10), z, 0.6))
    assert bulk_packing_fraction(np.array([0.58, 0.6, 0.59, 0.1, 0.0])) == pytest.approx(0.59)


def test_local_slope_exact_for_lines_and_parabolas():
    x = 0.0025 + 0.005 * np.arange(100)
    line = 0.3 - 0.55 * x
    np.testing.assert_allclose(local_slope(line, x), -0.55, rtol=1e-10)
    # least squares on a symmetric window gives a parabola's derivative at the centre
    par = 0.3 - 0.5 * x + 0.2 * x * x
    s = local_slope(par, x, window=0.05)
    inner = (x > 0.03) & (x < x[-1] - 0.03)
    np.testing.assert_allclose(s[inner], -0.5 + 0.4 * x[inner], rtol=1e-9)
    # 5 cm window on 5 mm bins: 11 points; cut at the ends, NaNs skipped
    par[10] = np.nan
    assert np.isfinite(local_slope(par, x)).all()
    assert np.isnan(local_slope(np.full(100, np.nan), x)).all()


def test_mean_slope_degrees_over_range():
    x = np.linspace(0, 0.69, 70)
    h = 0.4 - np.tan(np.radians(28.0)) * x
    h[x < 0.03] += 0.05  # a feed-zone bump left out by x_min
    assert mean_slope(h, x, x_min=0.03) == pytest.approx(28.0, abs=1e-9)
    assert mean_slope(np.stack([h, h]), x, x_min=0.03).shape == (2,)


def test_flux_of_a_known_profile():
    z = 0.001 + 0.002 * np.arange(50)
    phi = np.where(z < 0.08, 0.6, 0.0)
    u = np.where(z < 0.08, 0.2 * np.exp(-(0.08 - z) / 0.006), np.nan)
    q = flux(u, phi, z, 0.58)
    assert q == pytest.approx(0.6 / 0.58 * np.sum(np.nan_to_num(u) * 0.002))
    assert q == pytest.approx(0.6 / 0.58 * 0.2 * 0.006, rel=0.02)  # the integral


def test_deviations_vanish_for_the_q1_steady_state():
    W, q1 = 0.69, 11e-4
    x = np.linspace(0.005, 0.685, 69)
    t = np.linspace(-1, 3, 9)
    h = 0.3 - 0.5 * x[None, :] + q1 / W * t[:, None]
    np.testing.assert_allclose(surface_deviation(h, t, q1, W), 0, atol=1e-15)
    q = q1 * (1 - x / W)
    np.testing.assert_allclose(flux_deviation(q, x, q1, W), 0, atol=1e-18)
