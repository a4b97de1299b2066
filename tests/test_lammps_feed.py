"""The LAMMPS feed schedule: inserted volume follows T phi_bar int q dt within half a
particle, the falling stream never overlaps, impossible rates are refused."""

import math

import numpy as np
import pytest

from heapflow.backends.lammps_feed import SurfacePrediction, make_schedule
from heapflow.errors import ConfigError
from heapflow.feed import step_feed

GAP, PHI = 0.012, 0.58


def _schedule(q1=11e-4, q2=35e-4, t0=-0.3, t1=0.5, lf=0.03, v0=1.0, seed=3):
    feed = step_feed(q1, q2, 0.0, 0.2)
    surf = SurfacePrediction(area0=0.02, width=0.2, angle=28.0)
    sch = make_schedule(feed, t0, t1, gap=GAP, phi_bar=PHI, feed_zone_width=lf,
                        d_min=1.8e-3, d_max=2.2e-3, surface=surf, drop_height=0.2,
                        insertion_speed=v0, seed=seed)
    return feed, surf, sch


def test_inserted_volume_tracks_the_feed_integral_across_the_step():
    feed, _, sch = _schedule()
    t = np.linspace(-0.3, 0.5, 4001)
    target = GAP * PHI * np.array([feed.volume(-0.3, x) for x in t])
    v_max = math.pi / 6 * 2.2e-3**3
    err = np.abs(sch.inserted_volume(t) - target)
    assert err.max() <= 0.5 * v_max * (1 + 1e-9)
    # the achieved rate after the ramp is q2 T phi_bar
    sel = (sch.t > 0.25)
    rate = sch.volume[sel].sum() / (sch.t[sel].max() - 0.25)
    assert rate == pytest.approx(35e-4 * GAP * PHI, rel=0.02)


def test_insertion_plane_rises_with_the_predicted_surface():
    feed, surf, sch = _schedule()
    # spanning heap: dz/dt = q / W
    a, b = np.searchsorted(sch.t, [0.3, 0.5])
    slope = np.polyfit(sch.t[a:b], sch.z[a:b], 1)[0]
    assert slope == pytest.approx(35e-4 / 0.2, rel=0.02)
    assert sch.z[0] == pytest.approx(float(surf.h_left(0.0)) + 0.2, abs=1e-3)


def test_particles_stay_inside_the_feed_zone_and_never_overlap_in_free_fall():
    _, _, sch = _schedule(t1=0.2)
    r = 0.5 * sch.d
    assert np.all(sch.x - r > 0) and np.all(sch.x + r < 0.03)
    assert np.all(sch.y - r > 0) and np.all(sch.y + r < GAP)
    for tb in (0.0, 0.05, 0.1, 0.2):
        idx = np.flatnonzero((sch.t <= tb) & (sch.t > tb - 0.15))
        pos, _ = sch.state_at(idx, tb)
        diff = pos[:, None, :] - pos[None, :, :]
        dist = np.sqrt((diff**2).sum(-1))
        rs = r[idx][:, None] + r[idx][None, :]
        np.fill_diagonal(dist, np.inf)
        assert np.all(dist >= rs * (1 - 1e-9))


def test_schedule_is_reproducible_and_depends_on_the_seed():
    a = _schedule(t1=0.0)[2]
    b = _schedule(t1=0.0)[2]
    c = _schedule(t1=0.0, seed=4)[2]
    assert np.array_equal(a.x, b.x) and np.array_equal(a.d, b.d)
    assert not np.array_equal(a.x, c.x)


def test_impossible_rate_is_refused_before_the_run():
    with pytest.raises(ConfigError, match="cannot be inserted without overlap"):
        _schedule(q1=150e-4, q2=150e-4, lf=0.005, v0=0.05, t1=-0.2)
