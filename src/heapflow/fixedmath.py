"""Arithmetic whose bits do not depend on the processor.

Trajectories are chaotic: one last-bit difference in a mass or a position at the start grows
to a different (equally valid) heap within a few thousand steps. The paths that decide a
trajectory therefore use only what IEEE 754 rounds exactly on every x86-64 processor
(+, -, *, /, sqrt, comparisons) and, where a transcendental value is needed, take it from one
fixed implementation:

* numpy's float64 ``power``, ``cbrt``, ``exp``, ``log``, ``sin``, ``cos``, ``tan``,
  ``arctan2`` ... run Intel's SVML on processors with AVX-512 (``__svml_pow8`` and friends
  are in numpy's own binary) and the C library elsewhere; the two differ in the last bit for
  some inputs. So no numpy transcendental ufunc and no ``array ** p`` with p other than 2
  (numpy squares exactly) is used on an array that reaches the engine: cubes are products
  (:func:`cube`), a cube root is avoided (:func:`uniform_in_ball` samples by rejection).
* scalar constants that need a logarithm or a tangent (the damping ln e, the slope of a
  prepared heap) come from mpmath, pure-Python multiple-precision arithmetic, at 113 bits and
  rounded once to a double: the same value on every machine, libm or not.

``tests/test_fixedmath.py`` checks the values; ``tests/test_determinism.py`` scans the
trajectory modules for calls that would break this, and CI runs the scene pin a second time
under an emulated other processor (docs/dem.md, "Reproducibility").
"""

from __future__ import annotations

import mpmath
import numpy as np

#: a private mpmath context: the global ``mpmath.mp`` precision is the user's
_CTX = mpmath.MPContext()
_CTX.prec = 113


def log(x: float) -> float:
    """Natural logarithm of a positive double, the same bits everywhere."""
    return float(_CTX.log(_CTX.mpf(float(x))))


def tan_degrees(angle: float) -> float:
    """tan(angle) for an angle in degrees, the same bits everywhere."""
    return float(_CTX.tan(_CTX.radians(_CTX.mpf(float(angle)))))


def cube(x):
    """x^3 as x * x * x: exact IEEE products (numpy's ``x ** 3`` is a pow call)."""
    return x * x * x


def uniform_in_ball(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 3) points uniform in the unit ball, from ``rng.random`` by rejection in the cube.

    Only IEEE-exact operations, where the textbook form (a normal direction times u^(1/3))
    needs a cube root and, on some processors, numpy's SVML. Accepts pi/6 = 52 % of the cube;
    draws in blocks, so the stream consumed depends only on ``rng`` and ``n``.
    """
    out = np.empty((n, 3))
    filled = 0
    while filled < n:
        need = n - filled
        p = 2.0 * rng.random((2 * need + 16, 3)) - 1.0
        p = p[(p * p).sum(axis=1) <= 1.0][:need]
        out[filled:filled + p.shape[0]] = p
        filled += p.shape[0]
    return out


def dot3(a, b):
    """Row-wise dot product of (..., 3) arrays (broadcast), summed in the fixed order
    x, y, z: ``np.einsum``, ``@`` and ``np.linalg.norm`` hand such sums to SIMD or BLAS
    kernels whose order of addition may follow the processor."""
    a = np.asarray(a)
    b = np.asarray(b)
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]
