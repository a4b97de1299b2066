"""The wedge model (paper Eqs. 1-2).

After the feed rate changes from q1 to q2 at t = 0, a wedge of extra (or missing) material
grows on the rising surface. Approximating it by a triangle of surface angle alpha_w on top of
the old surface (angle alpha_1), overall mass conservation (Eq. 1) gives

    (1/2) x_f^2 (tan alpha_w - tan alpha_1) = (q2 - q1) t,

so the front advances as x_f = sqrt(C t) (Eq. 2) with the propagation constant

    C = 2 (q2 - q1) / (tan alpha_w - tan alpha_1)      (m^2/s),

until it reaches the endwall x = W at t_w = W^2 / C. Both signs of q2 - q1 work
(slow-to-fast and fast-to-slow); the two differences must have the same sign.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import ConfigError


def wedge_constant(q1: float, q2: float, alpha1: float, alpha_w: float) -> float:
    """Propagation constant C of Eq. 2 (m^2/s).

    ``q1``, ``q2``: feed rates per unit gap before and after the change (m^2/s);
    ``alpha1``: mean surface angle in the q1 steady state (degrees, the paper's alpha_1);
    ``alpha_w``: wedge angle (degrees, alpha_w). Raises ConfigError when q1 = q2, when
    tan alpha_w = tan alpha_1, or when the two differences have opposite signs (the wedge
    would have negative area).
    """
    dq = float(q2) - float(q1)
    dtan = math.tan(math.radians(alpha_w)) - math.tan(math.radians(alpha1))
    if dq == 0.0:
        raise ConfigError("feed: q1 equals q2, so there is no transition to model")
    if not math.isfinite(dtan) or abs(dtan) < 1e-12:
        raise ConfigError("model.alpha_w: tan(alpha_w) equals tan(alpha1), so C is undefined")
    c = 2.0 * dq / dtan
    if c <= 0:
        raise ConfigError(
            "model.alpha_w: the sign of tan(alpha_w) - tan(alpha1) must match the sign of "
            "q2 - q1 (a faster feed makes a steeper wedge)"
        )
    return c


def wall_arrival_time(width: float, c: float) -> float:
    """t_w = W^2 / C (s): when the wedge front reaches the endwall. ``width`` W in m,
    ``c`` C in m^2/s."""
    return float(width) ** 2 / float(c)


def front_position(t, c: float, width: float):
    """Wedge front position x_f(t) = sqrt(C t) (Eq. 2), held at W after t_w (m).

    ``t`` (s, float or array) is the time since the feed change; x_f = 0 for t <= 0.
    """
    t_arr = np.asarray(t, dtype=float)
    out = np.minimum(np.sqrt(np.clip(t_arr, 0.0, None) * c), width)
    return out if np.ndim(t) else float(out)


def wedge_surface_deviation(x, t, c: float, width: float, alpha1: float, alpha_w: float):
    """The triangular wedge itself: h~(x, t) = (x_f - x) (tan alpha_w - tan alpha_1) for
    x < x_f, 0 beyond (m), valid before t_w. ``x`` in m, ``t`` in s, angles in degrees."""
    dtan = math.tan(math.radians(alpha_w)) - math.tan(math.radians(alpha1))
    xf = front_position(t, c, width)
    return np.clip(np.asarray(xf) - np.asarray(x), 0.0, None) * dtan
