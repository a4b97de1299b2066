"""The general nonlinear surface model (beyond the paper).

The heap surface itself obeys mass balance dh/dt + dq/dx = 0 with a local flux-slope law
q = F(tan alpha), tan alpha = -dh/dx, the feed q(0, t) = the feed schedule, and no flux
through the endwall, q(W, t) = 0. It starts from the steady state of the initial feed rate
q1 (q = q1 (1 - x/W) everywhere, so tan alpha(x) = F^-1(q1 (1 - x/W)) and the surface rises
at v_r1 = q1 / W). With F linear, F = A tan alpha + B (the paper's Eq. 3 law), q~ obeys the
same diffusion equation as the Fickian model, so the two agree for a step; but any schedule
works (several steps, ramps, periodic feed) and the steady mean slopes follow from F alone:
for linear F, tan alpha = (q / 2 - B) / A.

Discretisation: finite volumes, 2 nx cells of width dx / 2 holding the surface deviation
u = h - h_1(x) - v_r1 t (h_1 the q1 steady surface); fluxes at the cell faces (which include
the output bin centres); integrated in time with scipy's BDF method between the feed
schedule's break points, with the analytic tridiagonal Jacobian. The flux is clipped at 0
(no uphill flow) unless ``allow_negative_flux``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq
from scipy.sparse import diags

from ..errors import ConfigError
from ..feed import FeedSchedule, PeriodicFeed, PiecewiseLinearFeed
from .grid import Grid


class FluxLaw:
    """q = F(tan alpha) (m^2/s) as a function of the local surface slope tan alpha."""

    def __call__(self, s):
        raise NotImplementedError

    def derivative(self, s):
        """dF/d(tan alpha) (m^2/s)."""
        raise NotImplementedError

    def inverse(self, q):
        """tan alpha with F(tan alpha) = q (F must be increasing)."""
        raise NotImplementedError

    def describe(self) -> str:
        raise NotImplementedError


@dataclass(frozen=True)
class LinearFluxLaw(FluxLaw):
    """F = A tan alpha + B: the paper's q = -A dh/dx + B (Eq. 3). A, B in m^2/s."""

    A: float
    B: float = 0.0

    def __call__(self, s):
        return self.A * np.asarray(s) + self.B

    def derivative(self, s):
        return np.full(np.shape(s), self.A)

    def inverse(self, q):
        return (np.asarray(q) - self.B) / self.A

    def describe(self) -> str:
        return f"linear: q = {self.A:.6g} tan(alpha) + {self.B:.6g} (m^2/s)"


@dataclass(frozen=True)
class PolynomialFluxLaw(FluxLaw):
    """F = sum_i c_i tan^i alpha, coefficients c_i in m^2/s (lowest order first)."""

    coefficients: tuple[float, ...]

    def __call__(self, s):
        return np.polynomial.polynomial.polyval(np.asarray(s), self.coefficients)

    def derivative(self, s):
        d = np.polynomial.polynomial.polyder(self.coefficients)
        return np.polynomial.polynomial.polyval(np.asarray(s), d) * np.ones(np.shape(s))

    def inverse(self, q):
        q = np.atleast_1d(np.asarray(q, dtype=float))
        out = np.empty_like(q)
        for i, qi in enumerate(q):
            lo, hi = 0.0, 1.0
            for _ in range(60):
                if self(lo) <= qi <= self(hi):
                    break
                lo, hi = lo - (hi - lo), hi + (hi - lo)
            else:
                raise ConfigError(f"model.flux_law: no slope gives q = {qi:.4g} m^2/s")
            out[i] = brentq(lambda s, qi=qi: float(self(s)) - qi, lo, hi, xtol=1e-15)
        return out

    def describe(self) -> str:
        return "polynomial: q = " + " + ".join(
            f"{c:.6g} tan^{i}" for i, c in enumerate(self.coefficients)
        )


@dataclass(frozen=True)
class TableFluxLaw(FluxLaw):
    """F interpolated linearly in a table (tan alpha, q), extrapolated linearly from the
    end segments. q must increase strictly with tan alpha."""

    tan_alpha: tuple[float, ...]
    flux: tuple[float, ...]

    def __post_init__(self):
        s, q = np.asarray(self.tan_alpha, float), np.asarray(self.flux, float)
        if s.size < 2 or s.size != q.size:
            raise ConfigError("model.flux_law: a table needs >= 2 (tan_alpha, flux) pairs")
        if np.any(np.diff(s) <= 0) or np.any(np.diff(q) <= 0):
            raise ConfigError("model.flux_law: tan_alpha and flux must both increase")

    def _ext(self, xs, ys, v):
        xs, ys = np.asarray(xs, float), np.asarray(ys, float)
        v = np.asarray(v, dtype=float)
        out = np.interp(v, xs, ys)
        lo = v < xs[0]
        hi = v > xs[-1]
        out = np.where(lo, ys[0] + (v - xs[0]) * (ys[1] - ys[0]) / (xs[1] - xs[0]), out)
        out = np.where(hi, ys[-1] + (v - xs[-1]) * (ys[-1] - ys[-2]) / (xs[-1] - xs[-2]), out)
        return out

    def __call__(self, s):
        return self._ext(self.tan_alpha, self.flux, s)

    def derivative(self, s):
        xs, ys = np.asarray(self.tan_alpha), np.asarray(self.flux)
        slopes = np.diff(ys) / np.diff(xs)
        i = np.clip(np.searchsorted(xs, np.asarray(s), side="right") - 1, 0, slopes.size - 1)
        return slopes[i]

    def inverse(self, q):
        return self._ext(self.flux, self.tan_alpha, q)

    def describe(self) -> str:
        return f"table of {len(self.tan_alpha)} (tan alpha, q) points"


def steady_mean_slope(law: FluxLaw, q: float, width: float, n_quad: int = 64) -> float:
    """tan of the steady mean surface angle for the feed rate ``q`` (m^2/s) on a heap of
    width W (m): the least-squares slope of the steady surface, whose local slope is
    F^-1(q (1 - x/W)), i.e. (6 / W^3) int_0^W x (W - x) F^-1(q (1 - x/W)) dx. For linear F
    this is (q / 2 - B) / A."""
    z, w = np.polynomial.legendre.leggauss(n_quad)
    x = 0.5 * width * (z + 1.0)
    w = 0.5 * width * w
    s = law.inverse(q * (1.0 - x / width))
    return float(6.0 / width**3 * np.sum(w * x * (width - x) * s))


def feed_break_points(feed: FeedSchedule, t0: float, t1: float) -> np.ndarray:
    """Times in (t0, t1) where q(t) has a kink or a jump (s): the ODE solver restarts there."""
    if isinstance(feed, PiecewiseLinearFeed):
        pts = feed.times
    elif isinstance(feed, PeriodicFeed):
        k = np.arange(int(np.floor((t0 - feed.t_start) / feed.period)) - 1,
                      int(np.ceil((t1 - feed.t_start) / feed.period)) + 2)
        on = feed.duty * feed.period
        base = feed.t_start + k[:, None] * feed.period
        pts = (base + np.array([0.0, feed.ramp, on, on + feed.ramp])[None, :]).ravel()
        pts = pts[pts >= feed.t_start]
    else:
        pts = np.array([])
    pts = np.unique(np.asarray(pts, dtype=float))
    return pts[(pts > t0) & (pts < t1)]


@dataclass
class NonlinearResult:
    """Output of :func:`run_nonlinear` (SI): the flux deviation at the bin centres and the
    surface deviation bin means at ``times`` and on the solver's step history."""

    q_dev: np.ndarray
    h_dev: np.ndarray
    history_t: np.ndarray
    history_h: np.ndarray
    initial_surface: np.ndarray


def run_nonlinear(
    grid: Grid,
    times: np.ndarray,
    feed: FeedSchedule,
    law: FluxLaw,
    *,
    rtol: float = 1e-7,
    allow_negative_flux: bool = False,
    n_history: int = 200,
) -> NonlinearResult:
    """Solve dh/dt + dq/dx = 0, q = F(-dh/dx), q(0,t) = feed, q(W,t) = 0 on ``grid``.

    ``times`` (s, in the feed schedule's clock, >= the start) are the output times; the run
    starts from the q1 steady state at the earlier of 0 and the first break point of the
    schedule. Returns q~ = q - q1 (1 - x/W) (m^2/s) and h~ = h - h(x, 0) - v_r1 t (m), both on
    the bins; ``initial_surface`` is the q1 steady surface on the bins (m, arbitrary datum).
    """
    times = np.asarray(times, dtype=float)
    q1 = float(feed.initial_rate)
    width = grid.width
    d = grid.node_spacing
    y = grid.nodes
    n_cells = y.size - 1
    # steady state of q1: slopes at the interior faces
    s1 = law.inverse(q1 * (1.0 - y[1:-1] / width))
    if np.any(law.derivative(s1) <= 0):
        raise ConfigError("model.flux_law: F must increase with tan(alpha) over the heap")
    v_r1 = q1 / width
    dq_scale = max(abs(feed.max_rate() - q1), q1, 1e-12)
    atol = rtol * dq_scale * width / max(float(np.mean(law.derivative(s1))), 1e-12)

    def face_flux(u, t):
        s = s1 - np.diff(u) / d
        qf = law(s)
        if not allow_negative_flux:
            qf = np.maximum(qf, 0.0)
        return s, qf

    seg = {"a": 0.0, "b": 1.0, "qa": q1, "slope": 0.0}

    def set_segment(a: float, b: float) -> None:
        # q(t) is linear between break points; evaluate it from two interior points so that
        # the value on the far side of a jump at a or b is never used
        t1, t2 = a + 0.25 * (b - a), a + 0.75 * (b - a)
        r1, r2 = float(feed.rate(t1)), float(feed.rate(t2))
        seg.update(a=t1, qa=r1, slope=(r2 - r1) / (t2 - t1))

    def feed_rate(t):
        return seg["qa"] + seg["slope"] * (t - seg["a"])

    def rhs(t, u):
        _, qf = face_flux(u, t)
        q = np.concatenate([[feed_rate(t)], qf, [0.0]])
        return -np.diff(q) / d - v_r1

    def jac(t, u):
        s, qf = face_flux(u, t)
        fp = law.derivative(s) * np.ones(s.size)
        if not allow_negative_flux:
            fp = np.where(law(s) > 0.0, fp, 0.0)
        fp = fp / (d * d)
        main = np.zeros(n_cells)
        main[:-1] -= fp
        main[1:] -= fp
        return diags([fp, main, fp], [-1, 0, 1], format="csc")

    t_begin = min(0.0, float(times.min()) if times.size else 0.0)
    if isinstance(feed, PiecewiseLinearFeed):
        t_begin = min(t_begin, float(feed.times[0]))
    elif isinstance(feed, PeriodicFeed):
        t_begin = min(t_begin, float(feed.t_start))
    t_end = float(times.max()) if times.size else t_begin
    stops = np.unique(np.concatenate([[t_begin], feed_break_points(feed, t_begin, t_end),
                                      [t_end]]))
    u = np.zeros(n_cells)
    out_u = np.zeros((times.size, n_cells))
    out_u[times <= t_begin] = u
    hist_t, hist_u = [np.array([t_begin])], [u[None, :].copy()]
    t_hist = np.linspace(t_begin, t_end, n_history + 1)
    for a, b in zip(stops[:-1], stops[1:], strict=True):
        sel = (times > a) & (times <= b)
        set_segment(a, b)
        t_eval = np.concatenate([times[sel], t_hist[(t_hist > a) & (t_hist < b)], [b]])
        sol = solve_ivp(
            rhs, (a, b), u, method="BDF", jac=jac, rtol=rtol, atol=atol,
            t_eval=np.unique(t_eval),
        )
        if not sol.success:  # pragma: no cover - BDF failing means a bad flux law
            raise ConfigError(f"model: the nonlinear solver failed ({sol.message})")
        for j in np.nonzero(sel)[0]:
            out_u[j] = sol.y[:, np.searchsorted(sol.t, times[j])]
        u = sol.y[:, -1]
        hist_t.append(sol.t)
        hist_u.append(sol.y.T)
    ht = np.concatenate(hist_t)
    hu = np.concatenate(hist_u)
    keep = np.concatenate([[True], np.diff(ht) > 0])

    # fluxes at the bin centres (odd faces) and bin means of u (pairs of cells)
    s_all = s1[None, :] - np.diff(out_u, axis=1) / d
    qf_all = law(s_all)
    if not allow_negative_flux:
        qf_all = np.maximum(qf_all, 0.0)
    q_faces = np.concatenate(
        [np.array([feed.rate(t) for t in times])[:, None], qf_all, np.zeros((times.size, 1))],
        axis=1,
    )
    q_dev = q_faces[:, 1::2] - q1 * (1.0 - grid.centres / width)
    h_dev = 0.5 * (out_u[:, 0::2] + out_u[:, 1::2])
    hist_h = 0.5 * (hu[keep][:, 0::2] + hu[keep][:, 1::2])
    h_steady = np.concatenate([[0.0], -np.cumsum(s1 * d)])  # cell values, arbitrary datum
    h_steady_bins = 0.5 * (h_steady[0::2] + h_steady[1::2])
    return NonlinearResult(q_dev, h_dev, ht[keep], hist_h, h_steady_bins)
