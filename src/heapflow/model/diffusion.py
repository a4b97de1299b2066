"""Implicit finite-difference solver for dq~/dt = A d2q~/dx2 with fixed end values.

This is the after-arrival part of the moving-boundary model (paper Eq. 5 with
q~(0, t) = q~2 and q~(W, t) = 0) and the whole of the front-free Fickian model.

Scheme: second-order central differences on a uniform node grid, Crank-Nicolson in time,
the first ``n_startup`` steps backward Euler (Rannacher start-up, which damps the
oscillations Crank-Nicolson would otherwise keep from rough initial data), and time steps
graded from ``dt_first`` up to ``dt_max`` so that the fast early modes are resolved. Each
step is one tridiagonal solve with LAPACK's ``gtsv`` (the routine
:func:`scipy.linalg.solve_banded` uses for tridiagonal systems, called directly through
:func:`scipy.linalg.get_lapack_funcs` to skip its per-call checks).

Alongside q~ the solver integrates the cumulative flux through every node,
Q(x_k, t) = int q~(x_k, t') dt', with the quadrature that matches the time step
(trapezoid for Crank-Nicolson, right end point for backward Euler). The mean surface
deviation over a bin [x_a, x_b] is then exactly (Q(x_a) - Q(x_b)) / (x_b - x_a) (paper
Eq. 4 integrated over the bin and over time), so the heap area is conserved to round-off.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import get_lapack_funcs


@dataclass
class DiffusionRun:
    """What :func:`diffuse_fixed_ends` returns (SI units).

    ``out_q[j]``, ``out_cum[j]``: q~ (m^2/s) and the cumulative flux Q (m^2) at every node
    at ``out_times[j]``; ``step_times`` and ``step_cum``: Q after every time step (for the
    mean-slope history), starting with the initial state.
    """

    out_times: np.ndarray
    out_q: np.ndarray
    out_cum: np.ndarray
    step_times: np.ndarray
    step_cum: np.ndarray


def time_steps(
    t_start: float,
    t_end: float,
    stops,
    dt_max: float,
    dt_first: float,
    growth: float,
) -> np.ndarray:
    """Step end times from ``t_start`` to ``t_end`` (s): sizes grow geometrically by the
    factor ``1 + growth`` from ``dt_first`` up to ``dt_max``; every time in ``stops`` is hit
    exactly."""
    stops = np.unique(np.concatenate([np.asarray(stops, dtype=float), [t_end]]))
    stops = stops[(stops > t_start) & (stops <= t_end)]
    out = []
    t = t_start
    dt = min(dt_first, dt_max)
    for stop in stops:
        while t < stop:
            remaining = stop - t
            if remaining <= dt * (1.0 + 1e-9):
                t = stop
            elif remaining < 1.5 * dt:
                t = t + 0.5 * remaining  # two near-equal steps instead of one sliver
            else:
                t = t + dt
            out.append(t)
            dt = min(dt * (1.0 + growth), dt_max)
    return np.asarray(out)


def diffuse_fixed_ends(
    q_init: np.ndarray,
    cum_init: np.ndarray,
    dx: float,
    diffusivity: float,
    t_start: float,
    out_times,
    *,
    dt_max: float = 0.05,
    dt_first: float = 1e-3,
    growth: float = 0.25,
    n_startup: int = 2,
    theta: float = 0.5,
) -> DiffusionRun:
    """Advance dq~/dt = A d2q~/dx2 (paper Eq. 5) on uniform nodes with the end values of
    ``q_init`` held fixed.

    ``q_init`` (m^2/s) and ``cum_init`` (m^2): q~ and Q at the nodes at ``t_start`` (s);
    ``dx``: node spacing (m); ``diffusivity``: A (m^2/s); ``out_times``: times (s) at
    which to return the state (all >= t_start). ``theta`` = 0.5 is Crank-Nicolson,
    1 backward Euler. Returns a :class:`DiffusionRun`.
    """
    q = np.array(q_init, dtype=float)
    cum = np.array(cum_init, dtype=float)
    out_times = np.asarray(out_times, dtype=float)
    n = q.size
    if n < 3:
        raise ValueError("need at least 3 nodes")
    m = n - 2  # interior unknowns
    r0 = diffusivity / (dx * dx)
    t_end = float(out_times.max()) if out_times.size else t_start
    steps = time_steps(t_start, t_end, out_times, dt_max, dt_first, growth)

    out_q = np.empty((out_times.size, n))
    out_cum = np.empty((out_times.size, n))
    for j, to in enumerate(out_times):
        if to <= t_start:
            out_q[j], out_cum[j] = q, cum
    step_cum = np.empty((steps.size + 1, n))
    step_cum[0] = cum
    rhs = np.empty(m)
    (gtsv,) = get_lapack_funcs(("gtsv",), (rhs,))
    t = t_start
    for k, t_new in enumerate(steps):
        dt = t_new - t
        th = 1.0 if k < n_startup else theta
        a = th * dt * r0
        b = (1.0 - th) * dt * r0
        inner = q[1:-1]
        rhs[:] = inner
        if b:
            rhs += b * (q[2:] - 2.0 * inner + q[:-2])
        rhs[0] += a * q[0]  # end values are the same at both time levels
        rhs[-1] += a * q[-1]
        q_new = q.copy()
        off = np.full(m - 1, -a)
        *_, sol, info = gtsv(off, np.full(m, 1.0 + 2.0 * a), off.copy(), rhs)
        if info != 0:  # pragma: no cover - the matrix is diagonally dominant
            raise RuntimeError(f"tridiagonal solve failed (LAPACK gtsv info={info})")
        q_new[1:-1] = sol
        cum += dt * ((1.0 - th) * q + th * q_new)
        q = q_new
        t = t_new
        step_cum[k + 1] = cum
        hit = np.nonzero(out_times == t_new)[0]
        for j in hit:
            out_q[j], out_cum[j] = q, cum
    return DiffusionRun(
        out_times=out_times,
        out_q=out_q,
        out_cum=out_cum,
        step_times=np.concatenate([[t_start], steps]),
        step_cum=step_cum,
    )
