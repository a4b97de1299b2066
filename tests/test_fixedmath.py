"""heapflow.fixedmath: processor-independent values, checked against mpmath at high
precision (correct rounding), and the ball sampler's distribution."""

import math

import mpmath
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from heapflow import fixedmath


def correctly_rounded(f, x) -> float:
    ctx = mpmath.MPContext()
    ctx.prec = 400
    return float(f(ctx, ctx.mpf(x)))


@given(st.floats(min_value=1e-6, max_value=1.0, exclude_min=False))
@settings(max_examples=200, deadline=None)
def test_log_is_correctly_rounded(x):
    assert fixedmath.log(x) == correctly_rounded(lambda c, v: c.log(v), x)


@given(st.floats(min_value=-80.0, max_value=80.0))
@settings(max_examples=200, deadline=None)
def test_tan_degrees_is_correctly_rounded(a):
    assert fixedmath.tan_degrees(a) == correctly_rounded(lambda c, v: c.tan(c.radians(v)), a)


def test_values_agree_with_the_c_library_to_one_ulp():
    for e in (0.5, 0.8, 0.9, 0.95):
        assert abs(fixedmath.log(e) - math.log(e)) <= math.ulp(math.log(e))
    for a in (27.9, 29.7, 30.0, 35.0):
        ref = math.tan(math.radians(a))
        assert abs(fixedmath.tan_degrees(a) - ref) <= 2 * math.ulp(ref)
    assert fixedmath.tan_degrees(45.0) == 1.0


def test_the_global_mpmath_precision_does_not_change_a_value():
    before = fixedmath.log(0.8), fixedmath.tan_degrees(27.9)
    old = mpmath.mp.prec
    try:
        mpmath.mp.prec = 12
        assert (fixedmath.log(0.8), fixedmath.tan_degrees(27.9)) == before
    finally:
        mpmath.mp.prec = old


def test_cube_and_dot3_are_plain_products():
    x = np.random.default_rng(1).uniform(1e-4, 1e-3, 1000)
    assert np.array_equal(fixedmath.cube(x), x * x * x)
    assert np.allclose(fixedmath.cube(x), x**3, rtol=4e-16, atol=0)
    a = np.random.default_rng(2).normal(size=(50, 3))
    b = np.random.default_rng(3).normal(size=(50, 3))
    assert np.array_equal(fixedmath.dot3(a, b),
                          a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1] + a[:, 2] * b[:, 2])
    assert np.allclose(fixedmath.dot3(a, b), np.einsum("ij,ij->i", a, b), rtol=1e-14)
    assert np.allclose(fixedmath.dot3(a, [0.0, 0.0, -9.81]), -9.81 * a[:, 2])


def test_uniform_in_ball_is_uniform_and_reproducible():
    p = fixedmath.uniform_in_ball(np.random.default_rng(7), 20000)
    assert p.shape == (20000, 3)
    r = np.sqrt((p * p).sum(axis=1))
    assert r.max() <= 1.0
    # uniform in the ball: r^3 ~ U(0, 1), and each direction cosine ~ U(-1, 1)
    assert stats.kstest(r**3, "uniform").pvalue > 1e-3
    assert stats.kstest(p[:, 2] / r, "uniform", args=(-1, 2)).pvalue > 1e-3
    assert np.all(np.abs(p.mean(axis=0)) < 0.02)
    again = fixedmath.uniform_in_ball(np.random.default_rng(7), 20000)
    assert np.array_equal(p, again)


@pytest.mark.parametrize("n", [0, 1, 5])
def test_uniform_in_ball_small_counts(n):
    assert fixedmath.uniform_in_ball(np.random.default_rng(0), n).shape == (n, 3)
