"""Feed schedules q(t): the bulk volumetric feed rate per unit gap thickness (m^2/s).

One object serves the continuum models (boundary condition q(0, t)) and the DEM feed
inserter (target inserted solid volume = T * phi_bar * integral of q dt). Every schedule
gives the rate ``rate(t)`` and the exact integral ``volume(t0, t1)`` (m^2 per unit gap),
so an inserter can track the cumulative target without accumulating quadrature error.

Conventions
-----------
* ``t`` is the time of the study: the paper puts t = 0 at the feed change. Times before
  the first breakpoint hold the first rate, times after the last hold the last rate.
* A step ``q1 -> q2`` at ``t_change`` with a ramp of duration ``ramp`` changes linearly
  from ``q1`` at ``t_change`` to ``q2`` at ``t_change + ramp`` (the paper's change takes
  about 0.2 s). ``ramp = 0`` is an instantaneous jump.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import ConfigError, DataFileError


class FeedSchedule:
    """Base class. Subclasses implement ``rate`` and ``antiderivative``."""

    def rate(self, t):
        """Feed rate q(t) in m^2/s; ``t`` a float or array (s)."""
        raise NotImplementedError

    def antiderivative(self, t):
        """An antiderivative Q(t) of q(t) (m^2); only differences are meaningful."""
        raise NotImplementedError

    def volume(self, t0, t1):
        """Bulk area fed per unit gap between ``t0`` and ``t1``: integral of q dt (m^2)."""
        return self.antiderivative(t1) - self.antiderivative(t0)

    @property
    def initial_rate(self) -> float:
        """The rate long before any change, q1 (m^2/s)."""
        raise NotImplementedError

    @property
    def final_rate(self) -> float:
        """The rate after the last change (for periodic schedules: the mean rate)."""
        raise NotImplementedError

    def max_rate(self) -> float:
        """The largest rate the schedule ever asks for (m^2/s)."""
        raise NotImplementedError

    def change_times(self) -> np.ndarray:
        """Times (s) at which the rate starts to change (for plots and reports)."""
        return np.array([])


@dataclass(frozen=True)
class PiecewiseLinearFeed(FeedSchedule):
    """q(t) interpolated linearly between breakpoints ``(times[i], rates[i])``.

    Repeated times make a jump. Before the first (after the last) breakpoint the rate is
    the first (last) rate.
    """

    times: np.ndarray
    rates: np.ndarray
    _cum: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        t = np.asarray(self.times, dtype=float).ravel()
        q = np.asarray(self.rates, dtype=float).ravel()
        if t.size == 0 or t.size != q.size:
            raise ConfigError("feed: breakpoints need as many times as rates (at least one)")
        if np.any(~np.isfinite(t)) or np.any(~np.isfinite(q)):
            raise ConfigError("feed: times and rates must be finite")
        if np.any(np.diff(t) < 0):
            raise ConfigError("feed: breakpoint times must be non-decreasing")
        if np.any(q < 0):
            raise ConfigError("feed: rates must be >= 0")
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "rates", q)
        seg = 0.5 * (q[1:] + q[:-1]) * np.diff(t)
        object.__setattr__(self, "_cum", np.concatenate([[0.0], np.cumsum(seg)]))

    def rate(self, t):
        t_arr = np.asarray(t, dtype=float)
        if self.times.size == 1:
            out = np.full_like(t_arr, self.rates[0])
        else:
            # right-continuous at jumps: at a repeated time take the later value
            idx = np.searchsorted(self.times, t_arr, side="right")
            out = np.empty_like(t_arr)
            before = idx == 0
            after = idx >= self.times.size
            mid = ~(before | after)
            out[before] = self.rates[0]
            out[after] = self.rates[-1]
            i = idx[mid] - 1
            t0, t1 = self.times[i], self.times[i + 1]
            q0, q1 = self.rates[i], self.rates[i + 1]
            w = (t_arr[mid] - t0) / np.where(t1 > t0, t1 - t0, 1.0)
            out[mid] = q0 + w * (q1 - q0)
        return out if np.ndim(t) else float(out)

    def antiderivative(self, t):
        t_arr = np.asarray(t, dtype=float)
        tk, qk, ck = self.times, self.rates, self._cum
        idx = np.searchsorted(tk, t_arr, side="right")
        out = np.empty_like(t_arr)
        before = idx == 0
        after = idx >= tk.size
        mid = ~(before | after)
        out[before] = qk[0] * (t_arr[before] - tk[0])
        out[after] = ck[-1] + qk[-1] * (t_arr[after] - tk[-1])
        i = idx[mid] - 1
        dt = t_arr[mid] - tk[i]
        span = tk[i + 1] - tk[i]
        safe = np.where(span > 0, span, 1.0)
        with np.errstate(over="ignore", invalid="ignore"):
            slope = (qk[i + 1] - qk[i]) / safe
            ramp = 0.5 * slope * dt * dt
        # a ramp so short (a denormal span) that its slope overflows: the same area as
        # 0.5 dq (dt / span) dt, with dt / span in [0, 1]
        odd = ~np.isfinite(ramp)
        if np.any(odd):
            ramp[odd] = 0.5 * (qk[i + 1] - qk[i])[odd] * (dt[odd] / safe[odd]) * dt[odd]
        out[mid] = ck[i] + qk[i] * dt + ramp
        return out if np.ndim(t) else float(out)

    @property
    def initial_rate(self) -> float:
        return float(self.rates[0])

    @property
    def final_rate(self) -> float:
        return float(self.rates[-1])

    def max_rate(self) -> float:
        return float(self.rates.max())

    def change_times(self) -> np.ndarray:
        t, q = self.times, self.rates
        out = [t[i] for i in range(t.size - 1) if q[i + 1] != q[i]]
        return np.unique(np.asarray(out, dtype=float))


def constant_feed(rate: float) -> PiecewiseLinearFeed:
    """q(t) = ``rate`` for all t."""
    return PiecewiseLinearFeed(np.array([0.0]), np.array([rate]))


def step_feed(q1: float, q2: float, t_change: float = 0.0, ramp: float = 0.0):
    """q1 before ``t_change``, a linear ramp lasting ``ramp`` seconds, then q2."""
    if ramp < 0:
        raise ConfigError("feed.ramp: must be >= 0")
    return PiecewiseLinearFeed(np.array([t_change, t_change + ramp]), np.array([q1, q2]))


def piecewise_constant_feed(times, rates, ramp: float = 0.0) -> PiecewiseLinearFeed:
    """Rate ``rates[0]`` until ``times[1]``, then ``rates[1]`` ... ; ``times[0]`` is the
    start of the table. Each change is a linear ramp of duration ``ramp`` starting at the
    listed time."""
    t = np.asarray(times, dtype=float)
    q = np.asarray(rates, dtype=float)
    if t.size != q.size or t.size == 0:
        raise ConfigError("feed: a piecewise table needs as many times as rates")
    if np.any(np.diff(t) <= ramp):
        raise ConfigError("feed: table times must increase by more than the ramp")
    bt = [t[0]]
    bq = [q[0]]
    for i in range(1, t.size):
        bt += [t[i], t[i] + ramp]
        bq += [q[i - 1], q[i]]
    return PiecewiseLinearFeed(np.array(bt), np.array(bq))


@dataclass(frozen=True)
class PeriodicFeed(FeedSchedule):
    """Alternation between ``rate_a`` and ``rate_b``.

    Before ``t_start`` the rate is ``rate_b``. From ``t_start`` on, each period of length
    ``period`` begins with ``rate_a`` for ``duty * period`` seconds, then ``rate_b`` for the
    rest; each switch is a linear ramp of duration ``ramp`` that starts at the switch.
    """

    rate_a: float
    rate_b: float
    period: float
    duty: float = 0.5
    t_start: float = 0.0
    ramp: float = 0.0
    _cycle: PiecewiseLinearFeed = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        if self.period <= 0:
            raise ConfigError("feed.period: must be > 0")
        if not 0 < self.duty < 1:
            raise ConfigError("feed.duty: must lie strictly between 0 and 1")
        if self.ramp < 0:
            raise ConfigError("feed.ramp: must be >= 0")
        on = self.duty * self.period
        if self.ramp > min(on, self.period - on):
            raise ConfigError("feed.ramp: longer than a phase of the period")
        if self.rate_a < 0 or self.rate_b < 0:
            raise ConfigError("feed: rates must be >= 0")
        a, b, r, p = self.rate_a, self.rate_b, self.ramp, self.period
        cyc = PiecewiseLinearFeed(
            np.array([0.0, r, on, on + r, p]), np.array([b, a, a, b, b])
        )
        object.__setattr__(self, "_cycle", cyc)

    def _phase(self, t):
        s = (np.asarray(t, dtype=float) - self.t_start) / self.period
        k = np.floor(s)
        return k, (s - k) * self.period

    def rate(self, t):
        t_arr = np.asarray(t, dtype=float)
        _, ph = self._phase(t_arr)
        out = np.where(t_arr < self.t_start, self.rate_b, self._cycle.rate(ph))
        return out if np.ndim(t) else float(out)

    def antiderivative(self, t):
        t_arr = np.asarray(t, dtype=float)
        k, ph = self._phase(t_arr)
        per_cycle = self._cycle.antiderivative(self.period)
        inside = k * per_cycle + self._cycle.antiderivative(ph)
        out = np.where(t_arr < self.t_start, self.rate_b * (t_arr - self.t_start), inside)
        return out if np.ndim(t) else float(out)

    @property
    def initial_rate(self) -> float:
        return float(self.rate_b)

    @property
    def final_rate(self) -> float:
        return float(self._cycle.antiderivative(self.period) / self.period)

    def max_rate(self) -> float:
        return float(max(self.rate_a, self.rate_b))

    def change_times(self, t_end: float | None = None) -> np.ndarray:
        t_end = self.t_start + 10 * self.period if t_end is None else t_end
        n = int(np.ceil((t_end - self.t_start) / self.period)) + 1
        k = np.arange(max(n, 0))
        on = self.t_start + k * self.period
        off = on + self.duty * self.period
        out = np.sort(np.concatenate([on, off]))
        return out[out <= t_end]


def feed_from_csv(
    path: str | Path,
    time_unit: str = "s",
    rate_unit: str = "m^2/s",
    interpolation: str = "linear",
    ramp: float = 0.0,
) -> PiecewiseLinearFeed:
    """Read a feed table from a CSV file with two columns, time and rate.

    A header row is allowed (any row whose first cell is not a number is skipped). Units
    of the columns are given by ``time_unit`` and ``rate_unit``. ``interpolation`` is
    ``"linear"`` (between rows) or ``"previous"`` (piecewise constant: each rate holds
    until the next row's time, changing over ``ramp`` seconds).
    """
    from .units import parse_quantity

    path = Path(path)
    if not path.is_file():
        raise DataFileError(f"{path}: feed table not found")
    t_scale = parse_quantity(f"1 {time_unit}", "time", "feed.time_unit")
    q_scale = parse_quantity(f"1 {rate_unit}", "flux", "feed.rate_unit")
    times, rates = [], []
    with path.open(newline="") as fh:
        for lineno, row in enumerate(csv.reader(fh), start=1):
            cells = [c.strip() for c in row if c.strip() != ""]
            if not cells or cells[0].startswith("#"):
                continue
            try:
                tv = float(cells[0])
            except ValueError:
                if times:
                    raise DataFileError(f"{path}:{lineno}: not a number: {cells[0]!r}") from None
                continue  # header
            if len(cells) < 2:
                raise DataFileError(f"{path}:{lineno}: expected two columns (time, rate)")
            try:
                qv = float(cells[1])
            except ValueError:
                raise DataFileError(f"{path}:{lineno}: not a number: {cells[1]!r}") from None
            times.append(tv * t_scale)
            rates.append(qv * q_scale)
    if not times:
        raise DataFileError(f"{path}: no data rows")
    try:
        if interpolation == "linear":
            return PiecewiseLinearFeed(np.array(times), np.array(rates))
        if interpolation == "previous":
            return piecewise_constant_feed(times, rates, ramp=ramp)
    except ConfigError as exc:
        raise DataFileError(f"{path}: {exc}") from None
    raise ConfigError(f"feed.interpolation: {interpolation!r} is not 'linear' or 'previous'")
