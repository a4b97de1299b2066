"""One entry point for all continuum models: :func:`solve` returns an xarray Dataset.

Example (the paper's Fig. 3 case)::

    from heapflow.model import solve
    ds = solve("moving-front", width=0.69, feed=(11e-4, 35e-4), alpha1=27.9, alpha_w=29.7,
               A=0.028, B=-0.015, times=[0.25, 0.75, 2.0, 3.8, 6.5, 9.8])
    ds.q_dev.sel(t=2.0)      # q~ (m^2/s) on the bin centres ds.x (m)
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .. import __version__
from ..errors import ConfigError
from ..feed import FeedSchedule, PeriodicFeed, PiecewiseLinearFeed, constant_feed, step_feed
from .fickian import run_fickian
from .grid import Grid
from .moving_front import run_moving_front
from .nonlinear import FluxLaw, LinearFluxLaw, run_nonlinear, steady_mean_slope
from .output import build_dataset
from .wedge import wall_arrival_time, wedge_constant

VARIANTS = ("moving-front", "fickian", "nonlinear")

#: The output times of the paper's Fig. 3 (s).
FIG3_TIMES = (0.25, 0.75, 2.0, 3.8, 6.5, 9.8)

#: Default Crank-Nicolson steps (dt_max, dt_first in s; growth): the moving-front model
#: starts from the smooth similarity profile at t_w, the Fickian model from a jump at x = 0,
#: which needs small first steps. Both reach 1e-4 in the Fig. 3 case (see BENCHMARKS.md).
DEFAULT_STEPS = {
    "moving-front": (0.1, 1e-2, 0.5),
    "fickian": (0.05, 1e-4, 0.05),
}


def as_feed(feed) -> FeedSchedule:
    """A FeedSchedule from a schedule, a validated ``[feed]`` config section (anything with
    ``build()``), a pair (q1, q2) (a jump at t = 0) or one rate (m^2/s)."""
    if isinstance(feed, FeedSchedule):
        return feed
    if hasattr(feed, "build"):
        return feed.build()
    if isinstance(feed, int | float):
        return constant_feed(float(feed))
    if isinstance(feed, Sequence) and len(feed) == 2:
        return step_feed(float(feed[0]), float(feed[1]))
    raise ConfigError("feed: expected a feed schedule, a pair (q1, q2) or a rate")


def single_step(feed: FeedSchedule, variant: str) -> tuple[float, float, float]:
    """(q1, q2, t_step) of a schedule that changes once, monotonically, from q1 to q2.

    A ramp is replaced by the jump at t_step that feeds the same volume
    (the ramp's midpoint for a linear ramp). Raises ConfigError otherwise."""
    if not isinstance(feed, PiecewiseLinearFeed):
        raise ConfigError(
            f"feed: the {variant} model needs a single step q1 -> q2 (kind = \"step\"); "
            "use variant \"nonlinear\" for other schedules"
        )
    t, q = feed.times, feed.rates
    changing = np.nonzero(np.diff(q) != 0)[0]
    if changing.size == 0:
        raise ConfigError("feed: q1 equals q2, so there is no transition to model")
    i0, i1 = changing[0], changing[-1] + 1
    seg = np.diff(q[i0 : i1 + 1])
    if not (np.all(seg >= 0) or np.all(seg <= 0)):
        raise ConfigError(
            f"feed: the {variant} model needs a single step q1 -> q2; this schedule changes "
            "more than once (use variant \"nonlinear\")"
        )
    q1, q2 = float(q[0]), float(q[-1])
    ta, tb = float(t[i0]), float(t[i1])
    vol = float(feed.volume(ta, tb))
    t_step = (q2 * tb - q1 * ta - vol) / (q2 - q1)
    return q1, q2, t_step


def describe_feed(feed: FeedSchedule) -> str:
    """A JSON description of a schedule (for the output attributes)."""
    if isinstance(feed, PiecewiseLinearFeed):
        d = {"kind": "piecewise-linear", "times": feed.times.tolist(),
             "rates": feed.rates.tolist()}
    elif isinstance(feed, PeriodicFeed):
        d = {"kind": "periodic", "rate_a": feed.rate_a, "rate_b": feed.rate_b,
             "period": feed.period, "duty": feed.duty, "t_start": feed.t_start,
             "ramp": feed.ramp}
    else:
        d = {"kind": type(feed).__name__}
    return json.dumps(d)


def _tan(deg: float) -> float:
    return math.tan(math.radians(deg))


class Numerics(NamedTuple):
    """Numerical options of :func:`solve`.

    ``front_threshold`` (m): for the variants without an imposed front, x_f is where |h~|
    falls below it (the paper uses d/2); ``dt_max``, ``dt_first`` (s), ``growth``:
    Crank-Nicolson steps, growing by the factor 1 + growth from dt_first to dt_max (None:
    :data:`DEFAULT_STEPS`); ``rtol``: tolerance of the nonlinear variant's BDF
    integrator."""

    front_threshold: float = 1e-3
    dt_max: float | None = None
    dt_first: float | None = None
    growth: float | None = None
    rtol: float = 1e-7


def solve(
    variant: str = "moving-front",
    *,
    width: float,
    feed,
    A: float | None = None,
    times=FIG3_TIMES,
    alpha1: float | None = None,
    alpha_w: float | None = None,
    B: float | None = None,
    nx: int = 138,
    flux_law: FluxLaw | None = None,
    feed_zone_width: float = 0.03,
    slope_fit: str = "full",
    numerics: Numerics | None = None,
    allow_negative_flux: bool = False,
    feed_description: str | None = None,
):
    """Run a continuum model of the transition and return an xarray Dataset.

    ``variant``: "moving-front" (the paper's Eqs. 2-6, default), "fickian" (Eq. 5 on the
    whole heap from t = 0, no imposed front) or "nonlinear" (dh/dt + dq/dx = 0 with
    q = F(tan alpha), any feed schedule).

    Inputs (SI, angles in degrees): ``width`` W (m); ``feed`` a FeedSchedule, a pair
    (q1, q2) (jump at t = 0) or a constant rate (m^2/s); ``A`` (m^2/s) and ``B`` (m^2/s) of
    q = A tan alpha + B; ``times`` output times (s, >= 0, increasing; t is the feed
    schedule's clock, the change at t_step); ``alpha1`` alpha_1 and ``alpha_w`` alpha_w
    (degrees); ``nx`` number of output bins on [0, W]; ``flux_law`` a FluxLaw for the
    nonlinear variant (default linear A, B); ``slope_fit`` "full" or "beyond-feed-zone"
    (fit the mean slope only over x >= ``feed_zone_width``); ``numerics`` a
    :class:`Numerics` (front threshold, time steps, tolerance; default ``Numerics()``).

    Returns the Dataset described in :mod:`heapflow.model.output`.
    """
    times = _checked_inputs(variant, width, A, nx, times, slope_fit, feed_zone_width)
    num = Numerics() if numerics is None else numerics
    front_threshold, rtol = num.front_threshold, num.rtol
    dt_max, dt_first, growth = _checked_steps(variant, num.dt_max, num.dt_first, num.growth,
                                              rtol)
    feed = as_feed(feed)
    grid = Grid(float(width), nx)
    slope_x_min = feed_zone_width if slope_fit == "beyond-feed-zone" else 0.0

    q1 = float(feed.initial_rate)
    q2 = float(feed.final_rate)
    is_step, t_step = _transition(feed, variant)
    alpha1 = _resolved_alpha1(variant, q1, A, B, alpha1, alpha_w)
    c = t_wall = math.nan
    if is_step and alpha1 is not None and alpha_w is not None:
        c = wedge_constant(q1, q2, alpha1, alpha_w)
        t_wall = wall_arrival_time(width, c)

    law = None
    if variant == "nonlinear":
        law = _nonlinear_law(flux_law, A, B)
        sol = _solve_nonlinear(grid, times, feed, law, rtol, allow_negative_flux, slope_x_min)
    else:
        tau = np.clip(times - t_step, 0.0, None) if is_step else times
        step_kw = dict(dt_max=dt_max, dt_first=dt_first, growth=growth)
        sol = _solve_crank_nicolson(variant, grid, tau, t_step, q2 - q1, A, c, alpha1, step_kw)

    attrs = {
        "title": f"heapflow continuum model: {variant}",
        "variant": variant,
        "width": float(width),
        "q1": q1,
        "q2": q2,
        "t_step": t_step,
        "alpha1": alpha1,
        "alpha_w": alpha_w,
        "A": A,
        "B": B,
        "C": c,
        "t_wall": t_wall,
        "nx": nx,
        "feed": feed_description or describe_feed(feed),
        "feed_zone_width": float(feed_zone_width),
        "slope_fit": slope_fit,
        "front_threshold": float(front_threshold),
        "q_dev_scale": q2 - q1,
        "h_dev_scale": float(width) * _fig3_slope_scale(q1, q2, width, A, alpha1, alpha_w, law),
        "tan_alpha_initial": sol.tan_ref,
        "heapflow_version": __version__,
    }
    if variant == "nonlinear":
        attrs.update(
            flux_law=law.describe(),
            rtol=rtol,
            allow_negative_flux=allow_negative_flux,
            alpha1_steady=math.degrees(math.atan(steady_mean_slope(law, q1, width))),
            alpha2_steady=math.degrees(math.atan(steady_mean_slope(law, q2, width))),
        )
    else:
        attrs.update(dt_max=dt_max, dt_first=dt_first, growth=growth)
    return build_dataset(
        x=grid.centres, times=times, q_dev=sol.q_dev, h_dev=sol.h_dev, q1=q1,
        width=float(width), tan_ref=sol.tan_ref, x_front=sol.x_front,
        history_t=sol.history_t, history_h=sol.history_h, history_x_front=sol.history_x_front,
        front_threshold=front_threshold, slope_x_min=slope_x_min, attrs=attrs,
    )


def _checked_inputs(variant, width, A, nx, times, slope_fit, feed_zone_width) -> np.ndarray:
    """Validate :func:`solve`'s inputs (ConfigError naming the key); the times as an array."""
    if variant not in VARIANTS:
        raise ConfigError(f"model.variant: {variant!r} is not one of {', '.join(VARIANTS)}")
    if not (isinstance(width, int | float) and math.isfinite(width) and width > 0):
        raise ConfigError("geometry.width: must be a positive length (m)")
    if A is not None and not (math.isfinite(A) and A > 0):
        raise ConfigError("model.A: must be > 0 (m^2/s)")
    if not (isinstance(nx, int) and nx >= 4):
        raise ConfigError("model.nx: need at least 4 bins")
    times = np.atleast_1d(np.asarray(times, dtype=float))
    if times.size == 0:
        raise ConfigError("model.times: give at least one output time")
    if not np.all(np.isfinite(times)) or np.any(times < 0):
        raise ConfigError("model.times: times must be finite and >= 0 (s)")
    if np.any(np.diff(times) <= 0):
        raise ConfigError("model.times: times must increase")
    if slope_fit not in ("full", "beyond-feed-zone"):
        raise ConfigError("model.slope_fit: must be \"full\" or \"beyond-feed-zone\"")
    if not 0 <= feed_zone_width < width:
        raise ConfigError("geometry.feed_zone_width: must lie in [0, width)")
    return times


def _checked_steps(variant, dt_max, dt_first, growth, rtol) -> tuple[float, float, float]:
    """(dt_max, dt_first, growth) with :data:`DEFAULT_STEPS` for the None ones, all > 0."""
    defaults = DEFAULT_STEPS.get(variant, DEFAULT_STEPS["moving-front"])
    dt_max = defaults[0] if dt_max is None else float(dt_max)
    dt_first = defaults[1] if dt_first is None else float(dt_first)
    growth = defaults[2] if growth is None else float(growth)
    for key, v in (("dt_max", dt_max), ("dt_first", dt_first), ("growth", growth),
                   ("rtol", rtol)):
        if not (math.isfinite(v) and v > 0):
            raise ConfigError(f"model.{key}: must be > 0")
    return dt_max, dt_first, growth


def _transition(feed: FeedSchedule, variant: str) -> tuple[bool, float]:
    """(is_step, t_step): whether the schedule changes once, and when (nan if not).

    Only the nonlinear variant accepts another schedule; the others re-raise the
    ConfigError of :func:`single_step`."""
    try:
        _, _, t_step = single_step(feed, variant)
    except ConfigError:
        if variant != "nonlinear":
            raise
        return False, math.nan
    return True, t_step


def _resolved_alpha1(variant, q1, A, B, alpha1, alpha_w) -> float | None:
    """alpha_1 (degrees), from q1 / 2 = A tan alpha_1 + B for a Fickian run given only B;
    raises ConfigError when a variant lacks A, alpha_1 or alpha_w."""
    if variant in ("moving-front", "fickian"):
        if A is None:
            raise ConfigError(f"model.A: required by the {variant} variant")
        if alpha1 is None:
            if variant == "fickian" and B is not None:
                alpha1 = math.degrees(math.atan((q1 / 2.0 - B) / A))
            else:
                raise ConfigError(f"model.alpha1: required by the {variant} variant")
    if variant == "moving-front" and alpha_w is None:
        raise ConfigError("model.alpha_w: required by the moving-front variant")
    return alpha1


def _nonlinear_law(flux_law: FluxLaw | None, A, B) -> FluxLaw:
    """The given flux law, else the linear one q = A tan alpha + B."""
    if flux_law is not None:
        return flux_law
    if A is None or B is None:
        raise ConfigError("model.B: the nonlinear variant needs A and B (or a flux_law table)")
    return LinearFluxLaw(A, B)


@dataclass
class _Solution:
    """A variant's fields on the bins, its finer history and the initial surface slope."""

    q_dev: np.ndarray
    h_dev: np.ndarray
    history_t: np.ndarray
    history_h: np.ndarray
    x_front: np.ndarray | None
    history_x_front: np.ndarray | None
    tan_ref: float


def _solve_nonlinear(grid, times, feed, law, rtol, allow_negative_flux, slope_x_min):
    res = run_nonlinear(grid, times, feed, law, rtol=rtol,
                        allow_negative_flux=allow_negative_flux)
    x = grid.centres
    sel = x >= slope_x_min
    xs = x[sel] - x[sel].mean()
    tan_ref = -float(res.initial_surface[sel] @ xs / (xs @ xs))
    return _Solution(res.q_dev, res.h_dev, res.history_t, res.history_h, None, None, tan_ref)


def _solve_crank_nicolson(variant, grid, tau, t_step, dq, A, c, alpha1, step_kw):
    """The moving-front or Fickian run in time since the change ``tau``; its history is
    shifted to the schedule's clock (with the undisturbed state at t = 0 before a late
    change)."""
    if variant == "moving-front":
        raw = run_moving_front(grid, tau, dq, A, c, **step_kw)
    else:
        raw = run_fickian(grid, tau, dq, A, **step_kw)
    q_dev = grid.centre_values(raw.q)
    h_dev = grid.bin_means_from_cum(raw.cum)
    # the history is in time since the change; shift to the schedule's clock
    hist_t = raw.history_t + t_step
    hist_h = grid.bin_means_from_cum(raw.history_cum)
    if t_step > 0:
        hist_t = np.concatenate([[0.0], hist_t])
        hist_h = np.concatenate([np.zeros((1, grid.centres.size)), hist_h])
    x_front, hist_front = raw.x_front, raw.history_x_front
    if hist_front is not None and t_step > 0:
        hist_front = np.concatenate([[0.0], hist_front])
    return _Solution(q_dev, h_dev, hist_t, hist_h, x_front, hist_front, _tan(alpha1))


def _fig3_slope_scale(q1, q2, width, A, alpha1, alpha_w, law) -> float:
    """tan alpha_w - tan alpha_1 of the Fig. 3 normalisation h~ / (W (tan alpha_w -
    tan alpha_1)), from the angles, else the flux law's steady slopes, else (q2 - q1) / 2A."""
    if alpha1 is not None and alpha_w is not None:
        return _tan(alpha_w) - _tan(alpha1)
    if law is not None:
        return steady_mean_slope(law, q2, width) - steady_mean_slope(law, q1, width)
    if A is not None:
        return (q2 - q1) / (2.0 * A)
    return math.nan  # pragma: no cover
