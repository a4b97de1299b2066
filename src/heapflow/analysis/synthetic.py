"""Synthetic heaps with known answers, for tests, benchmarks and trying the pipeline.

:func:`similarity_fields` builds q~ and h~ from the paper's similarity solution (Eq. 6)
while the front x_f = sqrt(C t) (Eq. 2) is inside the heap, and after it reaches the
endwall (t_w = W^2 / C) relaxes q~ exponentially (time scale W^2 / (pi^2 A)) to the new
linear steady state q~2 (1 - x/W). h~ is always the exact integral of q~ = -A dh~/dx
(Eq. 3) with h~(x_f) = 0 before t_w and the wall height from mass balance after it, so the
flux-slope relation q = -A dh/dx + B holds exactly in the noise-free fields. This is a
test fixture with known constants, not a replacement for :mod:`heapflow.model`.

:func:`write_synthetic_run` writes such a heap as a run directory in the layout of
docs/contracts.md (``config.toml`` + ``run.h5`` with sampled ``/fields`` and/or particle
``/snapshots``), and :func:`heap_particles` fills a given surface with particles.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.special import erf

from ..io.atomic import atomic_path, atomic_write_text
from ..io.rundir import RunDir


def _G(u):
    """Antiderivative of erf: u erf(u) + exp(-u^2)/sqrt(pi)."""
    return u * erf(u) + np.exp(-u * u) / np.sqrt(np.pi)


@dataclass
class SyntheticHeap:
    """A transition q1 -> q2 with known constants (SI): flux-slope ``A`` (m^2/s), ``B``
    (m^2/s), propagation constant ``C`` (m^2/s), width ``W`` (m), base height ``h_wall``
    of the initial surface at the endwall (m)."""

    q1: float = 11e-4
    q2: float = 35e-4
    A: float = 0.028
    B: float = -0.015
    C: float = 0.117
    W: float = 0.69
    h_wall: float = 0.05

    @property
    def t_wall(self) -> float:
        """t_w = W^2 / C: when the front reaches the endwall (s)."""
        return self.W**2 / self.C

    @property
    def tau(self) -> float:
        return self.W**2 / (np.pi**2 * self.A)

    def front(self, t):
        """x_f(t) = sqrt(C t) (m), capped at W; 0 for t <= 0."""
        t = np.asarray(t, dtype=float)
        return np.minimum(np.sqrt(self.C * np.clip(t, 0, None)), self.W)

    def initial_surface(self, x):
        """h(x, 0): the q1 steady state with q1 (1 - x/W) = -A dh/dx + B (m)."""
        x = np.asarray(x, dtype=float)
        W, A, B, q1 = self.W, self.A, self.B, self.q1
        f = lambda s: (B - q1) * s / A + q1 * s * s / (2 * A * W)  # noqa: E731
        return self.h_wall + f(x) - f(W)

    def _pre(self, x, t):
        """q~, h~ for 0 < t <= t_w (Eq. 6 and its integral)."""
        dq = self.q2 - self.q1
        s = np.sqrt(4 * self.A * t)
        xf = np.sqrt(self.C * t)
        lam = xf / s
        el = erf(lam)
        u = np.minimum(x, xf) / s
        q = np.where(x < xf, dq * (1 - erf(u) / el), 0.0)
        h = np.where(x < xf, dq / self.A * ((xf - np.minimum(x, xf))
                                           - s / el * (_G(lam) - _G(u))), 0.0)
        return q, h

    def deviations(self, x, t):
        """(q~, h~) on the grid ``x (nx)`` x ``t (nt)``; arrays ``(nt, nx)`` (m^2/s, m)."""
        x = np.asarray(x, dtype=float)
        t = np.atleast_1d(np.asarray(t, dtype=float))
        q = np.zeros((t.size, x.size))
        h = np.zeros((t.size, x.size))
        tw, W, A, dq = self.t_wall, self.W, self.A, self.q2 - self.q1
        qw, hw = self._pre(x, tw)
        s = np.sqrt(4 * A * tw)
        lam = W / s
        dqw_dx_W = -dq * 2 / np.sqrt(np.pi) * np.exp(-lam * lam) / (s * erf(lam))
        # integral from x to W of the wall-time profile q_w minus the steady one
        int_qw = A * hw  # = integral_x^W q_w dx'
        int_qss = dq * ((W - x) - (W**2 - x**2) / (2 * W))
        for i, ti in enumerate(t):
            if ti <= 0:
                continue
            if ti <= tw:
                q[i], h[i] = self._pre(x, ti)
                continue
            e = np.exp(-(ti - tw) / self.tau)
            qss = dq * (1 - x / W)
            q[i] = qss + (qw - qss) * e
            hW = dq / W * (ti - tw) - (dqw_dx_W + dq / W) * self.tau * (1 - e)
            h[i] = hW + (int_qss + (int_qw - int_qss) * e) / A
        return q, h

    def fields(self, x, t):
        """(q, h, q~, h~) on the grid, ``(nt, nx)`` each."""
        qd, hd = self.deviations(x, t)
        x = np.asarray(x, dtype=float)
        t = np.atleast_1d(np.asarray(t, dtype=float))
        q = qd + self.q1 * (1 - x / self.W)
        h = hd + self.initial_surface(x)[None, :] + (self.q1 / self.W) * t[:, None]
        return q, h, qd, hd


def similarity_fields(heap: SyntheticHeap, t, dx: float = 0.010):
    """An xarray Dataset in the fields layout (no particles: ``flux``, ``surface_height``,
    ``q_dev``, ``h_dev``, ``slope``, ``x_front`` exact) on bin centres of width ``dx``."""
    import xarray as xr

    x = dx * (np.arange(int(round(heap.W / dx))) + 0.5)
    t = np.asarray(t, dtype=float)
    q, h, qd, hd = heap.fields(x, t)
    slope = (q - heap.B) / (-heap.A)
    return xr.Dataset(
        {"flux": (("t", "x"), q), "surface_height": (("t", "x"), h),
         "q_dev": (("t", "x"), qd), "h_dev": (("t", "x"), hd), "slope": (("t", "x"), slope),
         "x_front": (("t",), np.where(t > 0, heap.front(t), np.nan))},
        coords={"t": t, "x": x},
        attrs={"width": heap.W, "q1": heap.q1, "q2": heap.q2, "A": heap.A, "B": heap.B,
               "C": heap.C, "kind": "synthetic"},
    )


# --- sampled fields and particles ------------------------------------------------------


def sampled_bins(h, q, z_edges, phi_p: float, phi_bar: float, depth: float):
    """Exact bin averages of phi and u for a packing of solid fraction ``phi_p`` under
    the surface ``h (..., nx)`` with the flowing-layer profile
    u = u_s exp(-(h - z) / depth), u_s set so that (1/phi_bar) int u phi dz = q.
    Returns ``(phi, u)`` of shape ``(..., nx, nz)`` (u NaN in empty bins)."""
    h = np.asarray(h, dtype=float)[..., None]
    q = np.asarray(q, dtype=float)[..., None]
    lo, hi = z_edges[:-1], z_edges[1:]
    top = np.minimum(hi, h)
    length = np.clip(top - lo, 0, None)
    phi = phi_p * length / (hi - lo)
    us = q * phi_bar / (phi_p * depth * (1 - np.exp(-h / depth)))
    # integral of exp(-(h - z)/depth) over [lo, top]
    integ = depth * (np.exp(-(h - top) / depth) - np.exp(-(h - lo) / depth))
    with np.errstate(invalid="ignore", divide="ignore"):
        u = np.where(length > 0, us * integ / length, np.nan)
    return phi, u


def heap_particles(surface, x_max: float, gap: float, diameter: float, phi_p: float,
                   rng, velocity=None, z_min: float = 0.0):
    """Particles filling ``z_min <= z < surface(x)`` for ``0 <= x < x_max`` on a jittered
    lattice whose cells each hold one sphere, so the solid fraction is ``phi_p`` on
    average. ``surface(x)`` (m) and ``velocity(x, z)`` (m/s, x component) are callables.
    Returns ``(position (N,3), radius (N), velocity (N,3))``."""
    r = diameter / 2
    cell = (4 / 3 * np.pi * r**3 / phi_p) ** (1 / 3)
    ny = max(1, int(round(gap / cell)))
    cy = gap / ny
    cxz = np.sqrt(4 / 3 * np.pi * r**3 / (phi_p * cy))
    xc = cxz * (np.arange(int(np.ceil(x_max / cxz))) + 0.5)
    hmax = float(np.max(surface(xc))) + cxz
    zc = z_min + cxz * (np.arange(int(np.ceil((hmax - z_min) / cxz))) + 0.5)
    yc = cy * (np.arange(ny) + 0.5)
    X, Y, Z = np.meshgrid(xc, yc, zc, indexing="ij")
    X = X.ravel() + rng.uniform(-0.5, 0.5, X.size) * cxz
    Y = Y.ravel() + rng.uniform(-0.5, 0.5, Y.size) * (cy - 2 * r if cy > 2 * r else 0)
    Z = Z.ravel() + rng.uniform(-0.5, 0.5, Z.size) * cxz
    keep = (Z < surface(X)) & (X >= 0) & (X < x_max) & (Z >= z_min)
    pos = np.column_stack([X[keep], Y[keep], Z[keep]])
    rad = np.full(pos.shape[0], r)
    vel = np.zeros_like(pos)
    if velocity is not None:
        vel[:, 0] = velocity(pos[:, 0], pos[:, 2])
    return pos, rad, vel


def write_synthetic_run(rundir, heap: SyntheticHeap, t, gap: float = 0.012,
                        feed_zone_width: float = 0.03, diameter: float = 0.002,
                        phi_p: float = 0.58, depth: float = 0.006, fields: bool = True,
                        snapshot_times=None, noise: tuple[float, float] = (0.0, 0.0),
                        seed: int = 0, window: float = 0.05,
                        phi_bar_nominal: float | None = None, feed_rates=None):
    """Write ``rundir/config.toml`` and ``rundir/run.h5`` (docs/contracts.md, through the
    run store's writer :class:`heapflow.io.store.RunStoreWriter`) for the synthetic heap:
    sampled ``/fields`` at times ``t`` (exact bin averages, plus Gaussian noise of
    ``noise[0]`` m on h and relative ``noise[1]`` on u) and, at ``snapshot_times``,
    particle ``/snapshots`` filling the surface (flowing-layer velocity of e-folding
    ``depth``). ``phi_bar_nominal`` (default ``phi_p``) and ``feed_rates`` (q1, q2;
    default the heap's) are what the files claim: a heap packed at phi_p <
    phi_bar_nominal fed at the nominal rates receives the bulk rates
    q * phi_bar_nominal / phi_p. Returns the run directory."""
    from ..io.store import RunStoreWriter

    pb_nom = phi_p if phi_bar_nominal is None else float(phi_bar_nominal)
    fq1, fq2 = (heap.q1, heap.q2) if feed_rates is None else map(float, feed_rates)
    rundir = Path(rundir)
    rundir.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    t = np.asarray(t, dtype=float)
    cfg = (
        "# synthetic run (heapflow.analysis.synthetic)\n"
        f"[geometry]\nwidth = {heap.W!r}\ngap = {gap!r}\n"
        f"feed_zone_width = {feed_zone_width!r}\n\n"
        f"[feed]\nkind = \"step\"\nq1 = {fq1!r}\nq2 = {fq2!r}\nt_change = 0.0\n\n"
        f"[particles]\ndiameter = {diameter!r}\n"
    )
    atomic_write_text(RunDir(rundir).config, cfg)
    attrs = {"width": heap.W, "gap": gap, "phi_bar": pb_nom, "t_change": 0.0}
    xs = 0.005 * (np.arange(int(round(heap.W / 0.005))) + 0.5)
    xb = 0.010 * (np.arange(int(round(heap.W / 0.010))) + 0.5)
    with atomic_path(RunDir(rundir).run_file, suffix=".h5.tmp") as tmp:
        store = RunStoreWriter(tmp)
        if fields:
            _, hs, _, _ = heap.fields(xs, t)
            qb, hb, _, _ = heap.fields(xb, t)
            ztop = float(np.max(hb)) + 0.01
            ze = 0.002 * np.arange(int(np.ceil(ztop / 0.002)) + 1)
            phi, u = sampled_bins(hb, qb, ze, phi_p, phi_p, depth)
            if noise[0]:
                hs = hs + rng.normal(0, noise[0], hs.shape)
            if noise[1]:
                u = u * (1 + rng.normal(0, noise[1], u.shape))
            store.create(attrs, xs, xb, 0.5 * (ze[1:] + ze[:-1]), window, None)
            store.append(fields={"t": t, "surface_height": hs, "velocity_x": u,
                                 "packing_fraction": phi})
        else:
            store.create(attrs, xs, xb, [], window, None, fields=False)
        for i, ts in enumerate(np.asarray(snapshot_times if snapshot_times is not None
                                          else [], dtype=float)):
            pos, rad, v = _snapshot_particles(heap, ts, gap, diameter, phi_p, depth, rng)
            n = rad.size
            store.write_snapshot(i, ts, i, {
                "ids": np.arange(n, dtype=np.int64), "radius": rad, "position": pos,
                "velocity": v, "angular_velocity": np.zeros((n, 3)),
                "frozen": np.zeros(n, np.uint8)})
    return rundir


def _snapshot_particles(heap: SyntheticHeap, ts: float, gap, diameter, phi_p, depth, rng):
    """Particles filling the heap's surface at time ``ts``, moving with the flowing
    layer's exponential velocity profile of e-folding ``depth``."""
    def surf(xx):
        return heap.fields(np.atleast_1d(xx), [ts])[1][0]

    def vel(xx, zz):
        q, h, _, _ = heap.fields(xx, [ts])
        q, h = q[0], h[0]
        us = q / (depth * (1 - np.exp(-h / depth)))
        return us * np.exp(-(h - zz) / depth)

    return heap_particles(surf, heap.W, gap, diameter, phi_p, rng, velocity=vel)


def dump_frames(heap: SyntheticHeap, times, gap: float = 0.004, diameter: float = 0.002,
                phi_p: float = 0.58, depth: float = 0.006, seed: int = 0,
                timestep_dt: float = 1e-5, velocity_noise: float = 0.0) -> list[dict]:
    """Frames of the synthetic heap at ``times`` (s) as dicts for
    :func:`heapflow.io.dump.write_dump` (``id type x y z vx vy vz radius``, ``timestep`` =
    round(t / ``timestep_dt``) counted from the first time, ``time`` = t, box [0, W] x
    [0, gap] x [0, top]): particles filling the surface at each time on a jittered
    lattice (:func:`heap_particles`) with the flowing layer's velocity, plus Gaussian
    noise of ``velocity_noise`` m/s on vx. A test fixture for dump-reading paths."""
    rng = np.random.default_rng(seed)
    times = np.asarray(times, dtype=float)
    out = []
    for ts in times:
        pos, rad, v = _snapshot_particles(heap, float(ts), gap, diameter, phi_p, depth, rng)
        if velocity_noise:
            v[:, 0] += rng.normal(0.0, velocity_noise, v.shape[0])
        top = float(pos[:, 2].max() + diameter) if pos.size else diameter
        out.append({"timestep": int(round((ts - times[0]) / timestep_dt)), "time": float(ts),
                    "box": np.array([[0.0, heap.W], [0.0, gap], [0.0, top]]),
                    "id": np.arange(1, rad.size + 1), "type": np.ones(rad.size, int),
                    "x": pos[:, 0], "y": pos[:, 1], "z": pos[:, 2], "vx": v[:, 0],
                    "vy": v[:, 1], "vz": v[:, 2], "radius": rad})
    return out
