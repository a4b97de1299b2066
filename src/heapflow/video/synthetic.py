"""A synthetic bounded heap with a known surface, written as a run directory.

The test bed of the video pipeline while (and after) the DEM runs exist: particles packed
below a prescribed free surface h(x, t) that rises at v_r1 = q1 / W before the feed change
and grows the paper's wedge afterwards (Eq. 1-2: a triangle of slope tan(alpha_w) -
tan(alpha_1) behind the front x_f = sqrt(C t), C = 2 (q2 - q1) / (tan alpha_w -
tan alpha_1)), so that the area added is exactly (q2 - q1) t. Once the front reaches the
endwall the extra area spreads uniformly.

The particles: a jittered triangular lattice in each of the layers across the gap fills
the heap up to about d below the surface; a surface layer of grains tangent to the surface
from below (one chain per layer, each with its own phase) makes the top; a few grains
bounce just above the surface (which a surface finder must ignore); grains near the
surface move downslope with a speed that decays with depth. Deep grains are written once
to ``/static`` as the DEM's static-bed skipping does. Layout: docs/contracts.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..io.atomic import atomic_path
from ..io.rundir import RunDir


@dataclass(frozen=True)
class SyntheticHeap:
    """A heap of ``width`` W and ``gap`` T (m) of grains of ``diameter`` d (m), fed at
    ``q1`` then ``q2`` (m^2/s) from t = 0; surface slopes ``alpha1`` (steady) and
    ``alpha_w`` (wedge) in degrees; ``h_end`` the height at the endwall at t = 0 (m)."""

    width: float = 0.30
    gap: float = 0.006
    diameter: float = 0.002
    q1: float = 11e-4
    q2: float = 17e-4
    alpha1: float = 27.9
    alpha_w: float = 29.7
    h_end: float = 0.02
    flow_speed: float = 0.3
    saltation: float = 20.0  # grains bouncing above the surface, per metre of width
    _lattice: dict = field(default_factory=dict, compare=False, repr=False)

    @property
    def v_r1(self) -> float:
        """v_r1 = q1 / W, the steady rise velocity before the change (m/s)."""
        return self.q1 / self.width

    @property
    def dtan(self) -> float:
        return math.tan(math.radians(self.alpha_w)) - math.tan(math.radians(self.alpha1))

    @property
    def propagation_constant(self) -> float:
        """C = 2 (q2 - q1) / (tan alpha_w - tan alpha_1) (Eq. 2), m^2/s."""
        return 2.0 * (self.q2 - self.q1) / self.dtan

    def front(self, t):
        """The wedge front x_f = sqrt(C t) (m), capped at W; 0 for t <= 0."""
        t = np.asarray(t, dtype=float)
        return np.minimum(np.sqrt(self.propagation_constant * np.clip(t, 0.0, None)),
                          self.width)

    def surface_deviation(self, x, t):
        """h~(x, t) (m): the wedge; after it reached the endwall the extra area
        (q2 - q1) t - W^2 dtan / 2 is spread uniformly."""
        x = np.asarray(x, dtype=float)
        t = np.asarray(t, dtype=float)
        xf = self.front(t)
        tri = np.where(x < xf, self.dtan * (xf - x), 0.0)
        extra = (self.q2 - self.q1) * np.clip(t, 0.0, None) - 0.5 * self.dtan * xf**2
        return tri + np.clip(extra, 0.0, None) / self.width

    def surface_height(self, x, t):
        """The known free surface h(x, t) (m)."""
        x = np.asarray(x, dtype=float)
        t = np.asarray(t, dtype=float)
        ta1 = math.tan(math.radians(self.alpha1))
        return self.h_end + ta1 * (self.width - x) + self.v_r1 * t + \
            self.surface_deviation(x, t)

    def surface_slope(self, x, t):
        """dh/dx of the known surface."""
        x = np.asarray(x, dtype=float)
        ta1 = math.tan(math.radians(self.alpha1))
        return np.where(x < self.front(t), -ta1 - self.dtan, -ta1)

    def bin_average(self, x_centres, t, bin_width: float = 0.005, n: int = 41):
        """The known h averaged over bins of ``bin_width`` centred on ``x_centres`` at times
        ``t`` (a grid of n points per bin): what a binned measurement should recover."""
        off = (np.arange(n) + 0.5) / n - 0.5
        xs = np.asarray(x_centres)[:, None] + off[None, :] * bin_width
        t = np.asarray(t, dtype=float)
        return self.surface_height(xs[None, :, :], t[:, None, None]).mean(axis=-1)

    # --- particles -------------------------------------------------------------------

    def lattice(self, rng_seed: int = 1):
        """The bulk lattice (positions (N, 3)), built once."""
        if "pos" in self._lattice:
            return self._lattice["pos"]
        rng = np.random.default_rng(rng_seed)
        d = self.diameter
        a = 1.02 * d
        dz = a * math.sqrt(3.0) / 2.0
        n_y = max(1, int(self.gap // d))
        ys = (np.arange(n_y) + 0.5) * self.gap / n_y
        top = self.h_end + math.tan(math.radians(self.alpha_w)) * self.width + 0.2
        rows = np.arange(int(top / dz) + 1)
        pts = []
        for y in ys:
            for r in rows:
                x0 = 0.5 * d + (0.5 * a if r % 2 else 0.0) + rng.uniform(0.0, a)
                xs = np.arange(x0, self.width - 0.5 * d, a)
                z = 0.5 * d + r * dz
                pts.append(np.column_stack([xs, np.full_like(xs, y), np.full_like(xs, z)]))
        pos = np.vstack(pts)
        pos += rng.normal(0.0, 0.12 * d, pos.shape)
        pos[:, 1] = np.clip(pos[:, 1], 0.5 * d, self.gap - 0.5 * d)
        self._lattice["pos"] = pos
        return pos

    def particles(self, t: float, rng: np.random.Generator, t_static: float | None = None):
        """The grains at time ``t`` (s after the change): a dict with ``ids``, ``radius``,
        ``position``, ``velocity`` and ``static`` (bool: below the surface of
        ``t_static`` by more than 5 d, for ``/static``)."""
        d = self.diameter
        r = 0.5 * d
        lat = self.lattice()
        h_lat = self.surface_height(lat[:, 0], t)
        keep = lat[:, 2] + r <= h_lat - 0.6 * d
        ids_lat = np.nonzero(keep)[0].astype(np.int64)
        pos_lat = lat[keep]
        # surface layer: a chain of grains tangent to the surface from below per layer
        n_y = max(1, int(self.gap // d))
        ys = (np.arange(n_y) + 0.5) * self.gap / n_y
        chains = []
        for j, y in enumerate(ys):
            ta = math.tan(math.radians(self.alpha1))
            step = d * math.cos(math.atan(ta))
            x0 = r + (j / n_y + 0.37 * j) % 1.0 * step
            xs = np.arange(x0, self.width - r, step)
            xs = xs + rng.uniform(-0.03 * d, 0.03 * d, xs.size)
            slope = self.surface_slope(xs, t)
            zs = self.surface_height(xs, t) - r * np.sqrt(1.0 + slope**2)
            zs -= np.abs(rng.normal(0.0, 0.03 * d, xs.size))
            chains.append(np.column_stack([xs, np.full_like(xs, y), zs]))
        pos_surf = np.vstack(chains)
        n_salt = rng.poisson(self.saltation * self.width)
        xs = rng.uniform(0.05 * self.width, self.width - d, n_salt)
        zs = self.surface_height(xs, t) + rng.uniform(1.6 * d, 4.0 * d, n_salt)
        pos_salt = np.column_stack([xs, rng.uniform(r, self.gap - r, n_salt), zs])
        pos = np.vstack([pos_lat, pos_surf, pos_salt])
        big = 10_000_000
        ids = np.concatenate([ids_lat, big + np.arange(len(pos_surf)),
                              2 * big + np.arange(n_salt)]).astype(np.int64)
        depth = self.surface_height(pos[:, 0], t) - pos[:, 2]
        slope = self.surface_slope(pos[:, 0], t)
        speed = self.flow_speed * np.exp(-np.clip(depth, 0.0, None) / (3 * d))
        ux = speed / np.sqrt(1.0 + slope**2)
        vel = np.column_stack([ux, np.zeros_like(ux), ux * slope])
        static = np.zeros(len(pos), bool)
        if t_static is not None:
            static[: len(ids_lat)] = pos_lat[:, 2] + r < \
                self.surface_height(pos_lat[:, 0], t_static) - 5 * d
            vel[static] = 0.0
        rad = np.full(len(pos), r)
        return {"ids": ids, "radius": rad, "position": pos, "velocity": vel,
                "static": static}


def write_synthetic_run(rundir, heap: SyntheticHeap, times, t_change: float = 0.0,
                        seed: int = 0) -> Path:
    """Write ``RUNDIR/run.h5`` with one snapshot per time in ``times`` (s after the feed
    change; stored as simulation time ``t + t_change``) and the deep grains in
    ``/static``; the known surface is :meth:`SyntheticHeap.surface_height`. Returns the
    path of run.h5."""
    import h5py

    rundir = Path(rundir)
    rundir.mkdir(parents=True, exist_ok=True)
    times = np.asarray(times, dtype=float)
    rng = np.random.default_rng(seed)
    path = RunDir(rundir).run_file
    kw = {"compression": "gzip", "compression_opts": 1}
    with atomic_path(path, suffix=".h5") as tmp, h5py.File(tmp, "w") as f:
        f.attrs.update({"format": "heapflow-run", "version": 1, "width": heap.width,
                        "gap": heap.gap, "phi_bar": 0.58, "t_change": t_change,
                        "q1": heap.q1, "q2": heap.q2, "diameter": heap.diameter,
                        "feed_zone_width": 0.0})
        static_done = False
        snaps = f.create_group("snapshots")
        for k, t in enumerate(times):
            p = heap.particles(float(t), rng, t_static=float(times[0]))
            st = p["static"]
            if not static_done:
                g = f.create_group("static")
                _write_particles(g, {k2: v[st] for k2, v in p.items() if k2 != "static"},
                                 kw)
                g.create_dataset("time_removed",
                                 data=np.full(int(st.sum()), times[0] + t_change), **kw)
                static_ids = set(p["ids"][st].tolist())
                static_done = True
            live = ~np.isin(p["ids"], np.fromiter(static_ids, np.int64)) if static_ids \
                else np.ones(len(p["ids"]), bool)
            g = snaps.create_group(f"{k:06d}")
            g.attrs["time"] = float(t + t_change)
            g.attrs["step"] = k
            _write_particles(g, {k2: v[live] for k2, v in p.items() if k2 != "static"}, kw)
    return path


def _write_particles(g, p: dict, kw: dict) -> None:
    n = len(p["ids"])
    g.create_dataset("ids", data=p["ids"], **kw)
    g.create_dataset("radius", data=p["radius"], **kw)
    g.create_dataset("position", data=p["position"], **kw)
    g.create_dataset("velocity", data=p["velocity"], **kw)
    g.create_dataset("angular_velocity", data=np.zeros((n, 3)), **kw)
    g.create_dataset("frozen", data=np.zeros(n, np.uint8), **kw)
