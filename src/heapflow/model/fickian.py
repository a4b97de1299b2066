"""The front-free Fickian model (beyond the paper).

The same diffusion equation for the flux deviation (Eq. 5), but on the whole heap from the
moment of the change, with no imposed front: q~(x, 0) = 0, q~(0, t) = q~2, q~(W, t) = 0.
It is the linear flux-slope law (Eq. 3) applied everywhere, so dh~/dx = -q~/A holds at all
times (for t > 0) and the late-time mean slope is tan alpha_1 + q~2 / (2 A). Its exact
solution is a Fourier series (:func:`heapflow.model.series.fickian_series`); here it is
solved with the same Crank-Nicolson scheme as the moving-front model after arrival.
"""

from __future__ import annotations

import numpy as np

from .diffusion import diffuse_fixed_ends
from .grid import Grid, TransitionResult


def run_fickian(
    grid: Grid,
    times: np.ndarray,
    dq: float,
    diffusivity: float,
    *,
    dt_max: float,
    dt_first: float,
    growth: float,
) -> TransitionResult:
    """q~ and Q on ``grid`` at ``times`` (s since the change) for the Fickian model.

    ``dq`` = q~2 = q2 - q1 (m^2/s), ``diffusivity`` = A (m^2/s); time steps as in
    :func:`heapflow.model.diffusion.diffuse_fixed_ends`."""
    y = grid.nodes
    q0 = np.zeros(y.size)
    q0[0] = dq
    run = diffuse_fixed_ends(
        q0, np.zeros(y.size), grid.node_spacing, diffusivity, 0.0, np.asarray(times, float),
        dt_max=dt_max, dt_first=dt_first, growth=growth,
    )
    return TransitionResult(
        q=run.out_q,
        cum=run.out_cum,
        history_t=run.step_times,
        history_cum=run.step_cum,
        x_front=None,
        history_x_front=None,
    )
