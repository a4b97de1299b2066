"""Granular packings: a settled packing stays settled, nothing leaves a closed box, and a
poured pile stands at a sensible angle of repose."""

import math

import numpy as np
import pytest

from heapflow.dem import Callback, Material, PlaneWall, Simulation, State, box_walls

D = 2e-3


def test_settled_packing_stays_settled_in_a_closed_box():
    rng = np.random.default_rng(4)
    L, H = 7.5e-3, 20e-3
    g = (np.mgrid[0:3, 0:3, 0:6].reshape(3, -1).T + 0.5) * 2.4e-3 + [0.15e-3, 0.15e-3, 0.3e-3]
    rad = 0.5 * D * (1 + 0.1 * rng.uniform(-1, 1, len(g)))
    st = State.from_arrays(g, rad, density=2500.0, velocity=rng.normal(0, 0.3, (len(g), 3)))
    sim = Simulation(st, Material(), box_walls([0, 0, 0], [L, L, H]))
    lo, hi = np.zeros(3), np.array([L, L, H])
    worst = [0.0]

    def inside(s):
        p, r = s.state.position, s.state.radius[:, None]
        # penetration beyond 5% of a radius into any wall counts as leaving
        out = np.maximum(lo + 0.95 * r - p, 0) + np.maximum(p - (hi - 0.95 * r), 0)
        worst[0] = max(worst[0], float(out.max()))

    sim.add(Callback(inside, 20))
    m = sim.state.mass.mean()
    at_rest = 0.5 * len(g) * m * (1e-2 * np.sqrt(9.81 * D)) ** 2  # v_rms = 1% of sqrt(g d)
    # settled by a criterion, not after a fixed time: a chaotic settling reaches rest at a
    # different moment for every (equally valid) trajectory, e.g. on another processor
    sim.run_for(0.2)
    while sim.state.kinetic_energy() > 1e-3 * at_rest and sim.time < 1.0:
        sim.run_for(0.05)
    assert sim.state.kinetic_energy() < at_rest
    p0 = sim.state.position[np.argsort(sim.state.ids)].copy()
    sim.run_for(0.05)
    p1 = sim.state.position[np.argsort(sim.state.ids)]
    assert worst[0] == 0.0
    assert sim.state.kinetic_energy() < at_rest
    # no creep: in 50 ms half of the spheres moved by less than 1e-5 d and 95% by less than
    # 1e-3 d; a loose "rattler" in its cage may move, but at most 2 of the 54 by more than
    # 1% of a diameter and none by more than 10%. Over the seeds 1-12 the worst were a
    # median of 3.5e-7 d, a 95th percentile of 1.6e-5 d, one sphere beyond 1% and 2.3e-2 d.
    disp = np.linalg.norm(p1 - p0, axis=1)
    assert np.median(disp) < 1e-5 * D
    assert np.percentile(disp, 95) < 1e-3 * D
    assert np.count_nonzero(disp > 1e-2 * D) <= 2
    assert disp.max() < 0.1 * D
    # it is a packing: most particles touch others
    assert sim.contacts()[0].size > len(g)


def median_speed(sim) -> float:
    """The median speed (m/s) of the free spheres."""
    v = sim.state.velocity[~sim.state.frozen]
    return float(np.median(np.sqrt((v * v).sum(axis=1))))


@pytest.mark.slow
def test_collapsed_block_angle_of_repose():
    """mu = mu_w = 0.4, e = 0.8: a block of spheres settled against an end wall behind a
    gate, in a 3d-wide channel on a rough bed of frozen spheres, slumps when the gate is
    removed; the surface slope it comes to rest at is the angle of repose. Printed; it must
    lie in 15-40 degrees (frictional spheres without rolling resistance: ~20-25, steeper in
    narrow channels through sidewall friction)."""
    rng = np.random.default_rng(5)
    gap, length, width = 3 * D, 60e-3, 14e-3
    bx = np.arange(0.5 * D, length, D)
    by = np.arange(0.5 * D, gap, D)
    base = np.array([[x, y, 0.5 * D] for x in bx for y in by])
    a = 2.25e-3
    gx, gy, gz = np.mgrid[0:6, 0:3, 0:12]
    block = np.column_stack([(gx.ravel() + 0.5) * a, (gy.ravel() + 0.5) * (gap / 3),
                             D + (gz.ravel() + 0.5) * a])  # fmt: skip
    rad = 0.5 * D * (1 + 0.05 * rng.uniform(-1, 1, len(block)))
    rad = np.minimum(rad, gap / 6 - 1e-6)
    st = State.from_arrays(base, 0.5 * D, density=2500.0, frozen=True)
    walls = [
        PlaneWall([0, 0, 0], [1, 0, 0], name="end"),
        PlaneWall([0, 0, 0], [0, 1, 0], name="back"),
        PlaneWall([0, gap, 0], [0, -1, 0], name="front"),
        PlaneWall([0, 0, 0], [0, 0, 1], name="floor"),
    ]
    sim = Simulation(st, Material(), walls)
    sim.add_particles(block, rad, velocity=rng.normal(0, 0.05, (len(block), 3)))
    gate = sim.add_wall(PlaneWall([width, 0, 0], [-1, 0, 0], name="gate"))
    sim.run_for(0.05)
    gate.point = np.array([1.0, 0.0, 0.0])  # out of the way
    # at rest by a criterion (the median sphere slower than 0.1 mm/s), not after a fixed
    # time: over the seeds 1-12 the pile came to rest 0.35-0.55 s after the gate opened
    sim.run_for(0.25)
    while sim.time < 1.5 and median_speed(sim) > 1e-4:
        sim.run_for(0.05)
    assert median_speed(sim) < 1e-4
    s = sim.state
    free = ~s.frozen
    x = s.position[free, 0]
    top = s.position[free, 2] + s.radius[free]
    edges = np.arange(0, length + 1e-9, 2e-3)
    xc, h = [], []
    # the pile's surface from the end wall to its toe: a sphere that rolled off beyond an
    # empty bin is not part of it (one such sphere once made a seed's angle 9 deg)
    for lo_, hi_ in zip(edges[:-1], edges[1:], strict=True):
        m = (x >= lo_) & (x < hi_)
        if not m.any():
            break
        xc.append(0.5 * (lo_ + hi_))
        h.append(top[m].max())
    xc, h = np.array(xc), np.array(h)
    hmax = h.max()
    sel = (h > D + 0.2 * (hmax - D)) & (h < D + 0.8 * (hmax - D))
    assert sel.sum() >= 4
    slope = np.polyfit(xc[sel], h[sel], 1)[0]
    angle = math.degrees(math.atan(-slope))
    print(f"angle of repose (mu = 0.4, e = 0.8, 3d channel): {angle:.1f} deg")
    # seeds 1-12: 19.2-25.6 deg
    assert 15.0 < angle < 40.0
    # the bulk of the pile is at rest (spheres at the toe may still roll over the bed)
    speed = np.linalg.norm(s.velocity[free], axis=1)
    assert np.mean(speed > 0.01) < 0.25
