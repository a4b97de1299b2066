"""The feed inserter: inserted solid volume = T phi_bar * integral of q within one particle at
every moment, for every shared schedule; no overlaps; particles inside the feed zone."""

import math

import numpy as np
import pytest

from heapflow.feed import PeriodicFeed, constant_feed, piecewise_constant_feed, step_feed
from heapflow.heap.feeder import FeedInserter

LF, T, PHI, D, P = 0.03, 0.012, 0.58, 2e-3, 0.1
V_MIN = math.pi / 6 * (D * (1 - P)) ** 3
V_MAX = math.pi / 6 * (D * (1 + P)) ** 3


def make(seed=0, speed=1.0):
    return FeedInserter(LF, T, PHI, D, P, drop_height=0.2, slab_thickness=0.01, speed=speed,
                        rng=np.random.default_rng(seed))


def drive(ins, sched, t0, t1, dt, q_max):
    """Insert on the real cadence while the inserted particles fall ballistically (no
    engine); record the deficit just before and just after every insertion."""
    k = FeedInserter.interval_steps(dt, T, PHI, q_max, D * (1 - P))
    ins.set_surface(0.0)
    ins.switch(t0, sched)
    pos = np.zeros((0, 3))
    vel = np.zeros((0, 3))
    rad = np.zeros(0)
    before, after = [], []
    n = int(round((t1 - t0) / (k * dt)))
    for i in range(1, n + 1):
        t = t0 + i * k * dt
        h = k * dt
        pos = pos + vel * h + 0.5 * np.array([0, 0, -9.81]) * h * h
        vel = vel + np.array([0, 0, -9.81]) * h
        keep = pos[:, 2] > -0.5  # particles leave far below the slab
        pos, vel, rad = pos[keep], vel[keep], rad[keep]
        before.append(ins.target_volume(t) - ins.inserted_volume)
        p, v, r = ins.insert(t, pos, rad)
        after.append(ins.target_volume(t) - ins.inserted_volume)
        pos = np.concatenate([pos, p])
        vel = np.concatenate([vel, v])
        rad = np.concatenate([rad, r])
        if p.shape[0]:  # inside the feed zone, across the gap, no overlaps
            assert np.all(p[:, 0] - r >= -1e-15) and np.all(p[:, 0] + r <= LF + 1e-15)
            assert np.all(p[:, 1] - r >= -1e-15) and np.all(p[:, 1] + r <= T + 1e-15)
            assert np.all(p[:, 2] >= ins.z_feed)
            d = np.linalg.norm(pos[:, None, :] - p[None, :, :], axis=-1)
            rr = rad[:, None] + r[None, :]
            m = pos.shape[0] - p.shape[0]
            d[m:, :][np.arange(p.shape[0]), np.arange(p.shape[0])] = np.inf
            assert np.all(d >= rr - 1e-15)
    return np.array(before), np.array(after), ins


@pytest.mark.parametrize(
    "sched,t0,t1",
    [
        (step_feed(11e-4, 35e-4, 0.0, 0.2), -0.02, 0.22),  # slow to fast, the 0.2 s ramp
        (step_feed(35e-4, 11e-4, 0.0, 0.0), -0.05, 0.05),  # fast to slow, instantaneous
        (constant_feed(69e-4), 0.0, 0.06),
        (piecewise_constant_feed([0.0, 0.03, 0.06], [11e-4, 69e-4, 26e-4], ramp=0.01), 0, 0.1),
        (PeriodicFeed(35e-4, 11e-4, period=0.04, duty=0.5, t_start=0.01, ramp=0.005), 0, 0.1),
    ],
)
def test_inserted_volume_follows_the_integral_of_q(sched, t0, t1):
    before, after, ins = drive(make(), sched, t0, t1, 2.5e-6, sched.max_rate())
    # within one particle at every moment (just before an insertion is the worst moment)
    assert np.all(np.abs(before) <= V_MAX)
    assert np.all(np.abs(after) <= 0.5 * V_MAX + 1e-18)
    assert ins.failed_attempts == 0
    expected = T * PHI * sched.volume(t0, t1)
    assert ins.inserted_volume == pytest.approx(expected, abs=V_MAX)
    # the mean particle volume checks the diameter distribution (uniform in d +- 10 %)
    mean_v = ins.inserted_volume / ins.inserted_count
    assert mean_v == pytest.approx(math.pi / 6 * D**3 * (1 + P**2), rel=0.05)


def test_insertion_plane_follows_the_surface_and_never_goes_down():
    ins = make()
    ins.set_surface(0.05)
    assert ins.z_feed == pytest.approx(0.25)
    ins.set_surface(0.04)
    assert ins.z_feed == pytest.approx(0.25)
    ins.set_surface(float("nan"))
    assert ins.z_feed == pytest.approx(0.25)
    ins.set_surface(0.07)
    assert ins.z_feed == pytest.approx(0.27)


def test_a_blocked_slab_is_reported_not_overlapped():
    ins = make()
    ins.set_surface(0.0)
    ins.switch(0.0, constant_feed(35e-4))
    # a dense layer filling the whole insertion slab
    g = np.mgrid[0.001:LF:0.002, 0.001:T:0.002, 0.2:0.212:0.002].reshape(3, -1).T
    rad = np.full(g.shape[0], 1e-3)
    p, v, r = ins.insert(0.01, g, rad)
    assert p.shape[0] == 0
    assert ins.failed_attempts == 1
    assert ins.target_volume(0.01) - ins.inserted_volume > 10 * V_MAX  # the shortfall shows


def test_feed_off_inserts_nothing_and_the_target_is_continuous_across_switches():
    ins = make()
    ins.set_surface(0.0)
    p, _, _ = ins.insert(0.1, np.zeros((0, 3)), np.zeros(0))
    assert p.shape[0] == 0
    ins.switch(0.0, 11e-4)
    ins.insert(0.01, np.zeros((0, 3)), np.zeros(0))
    v = ins.target_volume(0.01)
    ins.switch(0.01, step_feed(11e-4, 35e-4))
    assert ins.target_volume(0.01) == pytest.approx(v)
    assert ins.target_volume(0.02) == pytest.approx(v + T * PHI * 35e-4 * 0.01)


def test_state_round_trip():
    a = make(seed=3)
    a.set_surface(0.01)
    sched = step_feed(11e-4, 35e-4, 0.0, 0.2)
    a.switch(0.0, sched)
    a.insert(0.01, np.zeros((0, 3)), np.zeros(0))
    b = make(seed=99)
    b.load_state(a.state(), sched)
    b.rng.bit_generator.state = a.rng.bit_generator.state
    pa = a.insert(0.02, np.zeros((0, 3)), np.zeros(0))
    pb = b.insert(0.02, np.zeros((0, 3)), np.zeros(0))
    assert np.array_equal(pa[0], pb[0]) and np.array_equal(pa[2], pb[2])
