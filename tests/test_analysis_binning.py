"""Volumetric binning: exact marginals, conservation, numba == numpy reference."""

import numpy as np
import pytest
from scipy import integrate

from heapflow.analysis.binning import bin_edges, bin_volume, bin_volume_numpy, cap_fraction


def test_cap_fraction_is_the_spherical_cap_volume():
    r = 1e-3
    for s in (-0.7e-3, 0.0, 0.3e-3, 0.9e-3):
        # volume below the plane z = s of a sphere of radius r at the origin
        vol, _ = integrate.quad(lambda z: np.pi * (r * r - z * z), -r, s)
        assert cap_fraction(s, r) == pytest.approx(vol / (4 / 3 * np.pi * r**3), rel=1e-10)
    assert cap_fraction(-2 * r, r) == 0.0 and cap_fraction(2 * r, r) == 1.0


def test_numba_kernel_matches_numpy_reference_and_conserves_volume():
    rng = np.random.default_rng(0)
    n = 3000
    pos = np.column_stack([rng.uniform(0.01, 0.19, n), rng.uniform(0, 0.012, n),
                           rng.uniform(0.01, 0.09, n)])
    rad = rng.uniform(0.9e-3, 1.1e-3, n)
    u = rng.normal(size=n)
    xe, ze = bin_edges(0, 0.2, 0.01), bin_edges(0, 0.1, 0.002)
    v1, m1 = bin_volume(pos, rad, u, xe, ze)
    v2, m2 = bin_volume_numpy(pos, rad, u, xe, ze)
    np.testing.assert_allclose(v1, v2, rtol=1e-12, atol=1e-20)
    np.testing.assert_allclose(m1, m2, rtol=1e-10, atol=1e-20)
    vp = 4 / 3 * np.pi * rad**3
    assert v1.sum() == pytest.approx(vp.sum(), rel=1e-12)
    assert m1.sum() == pytest.approx((vp * u).sum(), rel=1e-9)


def test_row_marginal_is_exact_for_a_particle_on_a_bin_face():
    # a sphere centred on the face z = 0.004 between two 2 mm bins splits 50/50 in z
    pos = np.array([[0.015, 0.006, 0.004]])
    v, _ = bin_volume(pos, np.array([1e-3]), np.array([0.0]), bin_edges(0, 0.03, 0.01),
                      bin_edges(0, 0.01, 0.002))
    vp = 4 / 3 * np.pi * 1e-9
    assert v[1, 1] == pytest.approx(vp / 2) and v[1, 2] == pytest.approx(vp / 2)
    assert v.sum() == pytest.approx(vp)


def test_accumulates_over_frames_and_drops_outside_parts():
    pos = np.array([[-0.0005, 0.006, 0.005]])  # centre outside the grid in x
    xe, ze = bin_edges(0, 0.02, 0.01), bin_edges(0, 0.01, 0.002)
    v, m = bin_volume(pos, np.array([1e-3]), np.array([2.0]), xe, ze)
    vp = 4 / 3 * np.pi * 1e-9
    # the part with x > 0 lies beyond the plane 0.5 mm above the centre
    one = vp * (1 - cap_fraction(0.0005, 1e-3))
    assert v.sum() == pytest.approx(one, rel=1e-12)
    bin_volume(pos, np.array([1e-3]), np.array([2.0]), xe, ze, v, m)
    assert v.sum() == pytest.approx(2 * one, rel=1e-12)
    assert m.sum() == pytest.approx(2.0 * 2 * one, rel=1e-12)


def test_uneven_edges_rejected():
    with pytest.raises(ValueError, match="equally spaced"):
        bin_volume(np.zeros((1, 3)), np.ones(1), np.zeros(1), [0, 1, 3], [0, 1])
