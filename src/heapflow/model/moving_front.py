"""The moving-boundary diffusion model (paper Eqs. 3-6), as the paper states it.

With the flux deviation q~ = q - q1 (1 - x/W) and the surface deviation
h~ = h(x, t) - h(x, 0) - v_r1 t, the local flux-slope law q = -A dh/dx + B (Eq. 3) and
mass balance dh~/dt + dq~/dx = 0 (Eq. 4) give dq~/dt = A d2q~/dx2 (Eq. 5).

* Before the wedge front reaches the endwall (t < t_w = W^2/C) Eq. 5 holds on the moving
  domain 0 < x < x_f = sqrt(C t) with q~(0) = q~2 = q2 - q1 and q~(x_f) = 0; its
  similarity solution is Eq. 6,
  q~ = q~2 [1 - erf(x / sqrt(4 A t)) / erf(x_f / sqrt(4 A t))], and q~ = 0 ahead of the front.
* After t_w, q~(W) = 0 and Eq. 5 is solved on [0, W] by Crank-Nicolson
  (:mod:`heapflow.model.diffusion`) from the similarity profile at t_w.
* h~ follows from Eq. 4 through the cumulative flux Q(x, t) = int_0^t q~(x, t') dt':
  the bin mean of h~ over [x_a, x_b] is (Q(x_a) - Q(x_b)) / (x_b - x_a). Before t_w, Q has
  a closed form (:func:`similarity_cumulative_flux`), so the wedge is exact there.

Because x_f / sqrt(4 A t) = sqrt(C / 4A) = lambda is constant, Eq. 6 is a fixed profile in
xi = x / x_f; the slope of h~ at the front, s_f = -2 q~2 exp(-lambda^2) /
(erf(lambda) sqrt(pi A C)), is frozen into the surface behind it (d/dt(dh~/dx + q~/A) = 0
inside the wedge), which is why this model ends steeper than the front-free one.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.special import erf, erfc

from .diffusion import diffuse_fixed_ends
from .grid import Grid, TransitionResult
from .wedge import front_position, wall_arrival_time


def similarity_flux(x, t, dq: float, diffusivity: float, c: float):
    """q~(x, t) of Eq. 6 (m^2/s) before the front reaches the wall; 0 ahead of the front.

    ``x`` (m) and ``t`` (s, since the change) broadcast; ``dq`` = q~2 = q2 - q1 (m^2/s);
    ``diffusivity`` = A (m^2/s); ``c`` = C (m^2/s).
    """
    x, t = np.broadcast_arrays(np.asarray(x, float), np.asarray(t, float))
    lam = math.sqrt(c / (4.0 * diffusivity))
    out = np.zeros(x.shape)
    inside = (t > 0) & (x * x < c * t)
    eta = x[inside] / np.sqrt(4.0 * diffusivity * t[inside])
    out[inside] = dq * (1.0 - erf(eta) / math.erf(lam))
    return out


def _antiderivative(b, t, lam):
    """P(t) with dP/dt = 1 - erf(b / sqrt t) / erf(lam), for b >= 0, t > 0 (s)."""
    s = np.sqrt(t)
    u = b / s
    int_erf = t * erf(u) + (2.0 * b * s / math.sqrt(math.pi)) * np.exp(-u * u) \
        - 2.0 * b * b * erfc(u)
    return t - int_erf / math.erf(lam)


def similarity_cumulative_flux(x, t, dq: float, diffusivity: float, c: float):
    """Q(x, t) = int_0^t q~(x, t') dt' for the similarity solution (m^2), closed form.

    The front passes x at t_x = x^2 / C; Q = 0 before. Same arguments as
    :func:`similarity_flux`.
    """
    x, t = np.broadcast_arrays(np.asarray(x, float), np.asarray(t, float))
    lam = math.sqrt(c / (4.0 * diffusivity))
    out = np.zeros(x.shape)
    inside = (t > 0) & (x * x < c * t)
    xi, ti = x[inside], t[inside]
    b = xi / (2.0 * math.sqrt(diffusivity))
    tx = xi * xi / c
    tx_safe = np.where(tx > 0, tx, 1.0)
    p_front = np.where(tx > 0, _antiderivative(b, tx_safe, lam), 0.0)
    out[inside] = dq * (_antiderivative(b, ti, lam) - p_front)
    return out


def similarity_surface_deviation(x, t, dq: float, diffusivity: float, c: float):
    """Point values of h~(x, t) = -dQ/dx for the similarity solution (m), closed form.

    h~ = K [sqrt(t) e^{-eta^2} - sqrt(pi) b erfc(eta) - (x/sqrt C) e^{-lam^2}
    + sqrt(pi) b erfc(lam)] with K = 2 q~2 / (erf(lam) sqrt(pi A)), b = x / (2 sqrt A),
    eta = x / sqrt(4 A t); 0 ahead of the front.
    """
    x, t = np.broadcast_arrays(np.asarray(x, float), np.asarray(t, float))
    lam = math.sqrt(c / (4.0 * diffusivity))
    out = np.zeros(x.shape)
    inside = (t > 0) & (x * x < c * t)
    xi, ti = x[inside], t[inside]
    b = xi / (2.0 * math.sqrt(diffusivity))
    eta = xi / np.sqrt(4.0 * diffusivity * ti)
    k = 2.0 * dq / (math.erf(lam) * math.sqrt(math.pi * diffusivity))
    sp = math.sqrt(math.pi)
    out[inside] = k * (
        np.sqrt(ti) * np.exp(-eta * eta)
        - sp * b * erfc(eta)
        - xi / math.sqrt(c) * math.exp(-lam * lam)
        + sp * b * math.erfc(lam)
    )
    return out


def front_slope(dq: float, diffusivity: float, c: float) -> float:
    """s_f = dh~/dx just behind the front (dimensionless), constant in time:
    -2 q~2 exp(-lambda^2) / (erf(lambda) sqrt(pi A C)), lambda = sqrt(C / 4A)."""
    lam = math.sqrt(c / (4.0 * diffusivity))
    return -2.0 * dq * math.exp(-lam * lam) / (math.erf(lam) * math.sqrt(math.pi * diffusivity * c))


def run_moving_front(
    grid: Grid,
    times: np.ndarray,
    dq: float,
    diffusivity: float,
    c: float,
    *,
    dt_max: float,
    dt_first: float,
    growth: float,
    n_history: int = 60,
) -> TransitionResult:
    """q~ and Q on ``grid`` at ``times`` (s since the change) for the moving-front model.

    Before t_w everything is closed form; after t_w Crank-Nicolson from the similarity
    profile. Also returns Q on a time history (for x_f(t) and the mean slope a(t)).
    """
    width = grid.width
    t_wall = wall_arrival_time(width, c)
    y = grid.nodes
    times = np.asarray(times, dtype=float)
    before = times <= t_wall
    q_out = np.empty((times.size, y.size))
    cum_out = np.empty((times.size, y.size))
    if before.any():
        tb = times[before][:, None]
        q_out[before] = similarity_flux(y[None, :], tb, dq, diffusivity, c)
        cum_out[before] = similarity_cumulative_flux(y[None, :], tb, dq, diffusivity, c)
    t_end = float(times.max()) if times.size else 0.0
    # history before arrival: closed form on a sqrt-spaced grid (the front moves as sqrt t)
    t_hist_end = min(t_end, t_wall)
    th = t_hist_end * np.linspace(0.0, 1.0, n_history + 1)[1:] ** 2 if t_hist_end > 0 \
        else np.array([])
    hist_t = [np.array([0.0]), th]
    hist_cum = [np.zeros((1, y.size)),
                similarity_cumulative_flux(y[None, :], th[:, None], dq, diffusivity, c)]
    if (~before).any():
        q_w = similarity_flux(y, t_wall, dq, diffusivity, c)
        q_w[0], q_w[-1] = dq, 0.0
        cum_w = similarity_cumulative_flux(y, t_wall, dq, diffusivity, c)
        cum_w[-1] = 0.0
        run = diffuse_fixed_ends(
            q_w, cum_w, grid.node_spacing, diffusivity, t_wall, times[~before],
            dt_max=dt_max, dt_first=dt_first, growth=growth,
        )
        q_out[~before] = run.out_q
        cum_out[~before] = run.out_cum
        hist_t.append(run.step_times[1:])
        hist_cum.append(run.step_cum[1:])
    return TransitionResult(
        q=q_out,
        cum=cum_out,
        history_t=np.concatenate(hist_t),
        history_cum=np.concatenate(hist_cum),
        x_front=front_position(times, c, width),
        history_x_front=front_position(np.concatenate(hist_t), c, width),
    )
