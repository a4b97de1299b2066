"""Eigenfunction (Fourier sine) series: exact solutions of dq~/dt = A d2q~/dx2 on [0, W]
with q~(0) = q~2 and q~(W) = 0, used as references for the numerical schemes.

With k_n = n pi / W and tau = t - t0,

    q~(x, t) = q~2 (1 - x/W) + sum_n b_n exp(-A k_n^2 tau) sin(k_n x),
    Q(x, t)  = Q(x, t0) + q~2 (1 - x/W) tau
               + sum_n b_n sin(k_n x) (1 - exp(-A k_n^2 tau)) / (A k_n^2),

where b_n are the sine coefficients of q~(x, t0) - q~2 (1 - x/W). For the front-free Fickian
model q~(x, 0) = 0, so b_n = -2 q~2 / (n pi) and h~ has the closed series
h~ = q~2 t / W + sum_n 2 q~2 W / (A n^2 pi^2) (1 - exp(-A k_n^2 t)) cos(k_n x).
"""

from __future__ import annotations

import numpy as np
from scipy.special import roots_legendre


def sine_coefficients(profile, width: float, dq: float, n_terms: int, n_quad: int = 1000):
    """b_n (m^2/s) of ``profile(x) - dq (1 - x/W)`` on [0, W] by Gauss-Legendre quadrature.

    ``profile`` is a vectorised function of x (m) returning q~ (m^2/s)."""
    z, w = roots_legendre(n_quad)
    x = 0.5 * width * (z + 1.0)
    w = 0.5 * width * w
    f = profile(x) - dq * (1.0 - x / width)
    k = np.arange(1, n_terms + 1) * np.pi / width
    return (2.0 / width) * (np.sin(np.outer(k, x)) @ (w * f))


def dirichlet_series(x, tau, width: float, diffusivity: float, dq: float, coeffs):
    """q~(x, t0 + tau) and the increase of Q since t0 from the series (m^2/s, m^2).

    ``x`` (m) array, ``tau`` (s) scalar >= 0, ``coeffs`` the b_n."""
    x = np.asarray(x, dtype=float)
    n = np.arange(1, len(coeffs) + 1)
    k = n * np.pi / width
    decay = np.exp(-diffusivity * k * k * tau)
    s = np.sin(np.outer(x, k))
    q = dq * (1.0 - x / width) + s @ (coeffs * decay)
    dcum = dq * (1.0 - x / width) * tau + s @ (coeffs * (1.0 - decay) / (diffusivity * k * k))
    return q, dcum


def fickian_series(x, t, width: float, diffusivity: float, dq: float, n_terms: int = 4000):
    """q~ (m^2/s) and h~ point values (m) of the front-free Fickian model at time ``t`` (s)
    after the change: diffusion on [0, W] from q~ = 0 with q~(0) = q~2, q~(W) = 0."""
    x = np.asarray(x, dtype=float)
    n = np.arange(1, n_terms + 1)
    k = n * np.pi / width
    decay = np.exp(-diffusivity * k * k * t)
    q = dq * (1.0 - x / width) - np.sin(np.outer(x, k)) @ (2.0 * dq / (n * np.pi) * decay)
    h = dq * t / width + np.cos(np.outer(x, k)) @ (
        2.0 * dq * width / (diffusivity * n * n * np.pi**2) * (1.0 - decay)
    )
    return q, h


def fickian_cumulative_flux(x, t, width: float, diffusivity: float, dq: float,
                            n_terms: int = 4000):
    """Q(x, t) (m^2) of the front-free Fickian model, for exact bin means of h~."""
    n = np.arange(1, n_terms + 1)
    coeffs = -2.0 * dq / (n * np.pi)
    return dirichlet_series(x, t, width, diffusivity, dq, coeffs)[1]
