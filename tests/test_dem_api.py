"""The engine's API: particles in and out, frozen particles, operations on triggers,
checkpoints, errors."""

import numpy as np
import pytest

from heapflow.dem import (
    After,
    Callback,
    Material,
    On,
    Operation,
    Periodic,
    PlaneWall,
    Simulation,
    State,
    box_walls,
)
from heapflow.errors import ConfigError, HeapflowError


def lattice(nx, ny, nz, d=2.1e-3, r=1e-3, seed=0, jitter=0.03):
    rng = np.random.default_rng(seed)
    g = np.mgrid[0:nx, 0:ny, 0:nz].reshape(3, -1).T * d + d
    rad = r * (1 + jitter * rng.uniform(-1, 1, len(g)))
    vel = rng.normal(0, 0.2, (len(g), 3))
    return g, rad, vel


def box_sim(nx=4, ny=4, nz=4, seed=0, Sim=Simulation, **kw):  # noqa: N803
    pos, rad, vel = lattice(nx, ny, nz, seed=seed)
    st = State.from_arrays(pos, rad, density=2500.0, velocity=vel)
    hi = np.array([nx + 1, ny + 1, nz + 3]) * 2.1e-3
    return Sim(st, Material(), box_walls([0, 0, 0], hi), **kw)


def by_id(sim, name="position"):
    s = sim.state
    return getattr(s, name)[np.argsort(s.ids)]


def test_state_views_and_masses():
    st = State.from_arrays([[0, 0, 0], [1, 0, 0]], [1e-3, 2e-3], density=2000.0)
    assert st.n == 2 and st.position.shape == (2, 3)
    assert st.mass[1] / st.mass[0] == pytest.approx(8.0)
    assert st.inertia[0] == pytest.approx(0.4 * st.mass[0] * 1e-6)
    assert list(st.ids) == [0, 1]
    with pytest.raises(ConfigError, match="radius"):
        State.from_arrays([[0, 0, 0]], -1.0, density=1.0)
    with pytest.raises(ConfigError, match="position"):
        State.from_arrays([[0, 0]], 1.0, density=1.0)


@pytest.mark.cuda_slow
def test_add_remove_freeze_keep_ids_and_history(Sim):  # noqa: N803
    sim = box_sim(Sim=Sim)
    sim.run(200)
    n0 = sim.state.n
    new = sim.add_particles([[5e-3, 5e-3, 14e-3]], 1e-3)
    assert new.tolist() == [n0] and sim.state.n == n0 + 1
    removed = sim.remove_particles([0, 1, 2])
    assert removed == 3 and sim.state.n == n0 - 2
    assert not np.isin(np.arange(3), sim.state.ids).any()
    # ids are never reused
    again = sim.add_particles([[5e-3, 8e-3, 14e-3]], 1e-3)
    assert again[0] == n0 + 1
    # frozen particles do not move, even under gravity
    fz = sim.state.ids[sim.state.position[:, 2] < 4e-3]
    sim.freeze(fz)
    p_before = sim.state.position[sim.state.rows_of(fz)].copy()
    sim.run(300)
    assert np.array_equal(sim.state.position[sim.state.rows_of(fz)], p_before)
    free = ~sim.state.frozen
    assert np.any(sim.state.velocity[free] != 0)
    sim.freeze(fz, frozen=False)
    assert not sim.state.frozen.any()
    with pytest.raises(ConfigError, match="id"):
        sim.remove_particles([10**6])


def test_frozen_particles_still_push(Sim):  # noqa: N803
    """A free sphere resting on a frozen one is held up by it."""
    r = 1e-3
    st = State.from_arrays([[0, 0, r], [0, 0, 3 * r]], r, density=2500.0, frozen=[True, False])
    sim = Sim(st, Material())
    sim.run(4000)
    z = by_id(sim)[:, 2]
    assert z[0] == r
    assert z[1] == pytest.approx(3 * r, abs=1e-5)


def test_operations_run_on_triggers_in_order(Sim):  # noqa: N803
    sim = box_sim(2, 2, 2, Sim=Sim)
    log = []
    sim.add(Callback(lambda s: log.append(("p", s.step)), Periodic(10)))
    sim.add(Callback(lambda s: log.append(("on", s.step)), On(15)))
    stopper = sim.add(Callback(lambda s: s.stop(), After(24)))
    done = sim.run(100)
    assert done == 25 and sim.step == 25
    assert log == [("p", 10), ("on", 15), ("p", 20)]
    assert sim.time == pytest.approx(25 * sim.dt)
    with pytest.raises(ConfigError):
        sim.add(lambda s: None)

    class Inserter(Operation):
        def act(self, sim):
            sim.add_particles([[3e-3, 3e-3, 9e-3]], 1e-3)

    sim.operations.remove(stopper)
    n = sim.state.n
    sim.add(Inserter(Periodic(5)))
    assert sim.run(10) == 10

    assert sim.state.n == n + 2


def test_overlap_query(Sim):  # noqa: N803
    sim = box_sim(2, 2, 2, Sim=Sim)
    p = sim.state.position
    hit = sim.overlaps([p[0], p[0] + [0, 0, 1.0]], 1e-3)
    assert hit.tolist() == [True, False]


@pytest.mark.cuda_slow
def test_checkpoint_restart_is_bitwise_identical(Sim):  # noqa: N803
    sim = box_sim(seed=3, Sim=Sim)
    sim.walls[4].velocity = np.array([0.0, 0.0, 0.0])
    sim.run(700)
    d = sim.checkpoint_arrays()
    assert d["contact_history"].shape[0] > 0
    twin = Sim.from_checkpoint_arrays(d)
    sim.run(800)
    twin.run(800)
    for name in ("position", "velocity", "angular_velocity"):
        assert np.array_equal(by_id(sim, name), by_id(twin, name)), name
    assert twin.step == sim.step and twin.time == sim.time
    bad = dict(d)
    del bad["wall_history"]
    with pytest.raises(HeapflowError, match="wall_history"):
        Simulation.from_checkpoint_arrays(bad)


@pytest.mark.cuda_slow
def test_results_do_not_depend_on_skin_or_sorting(Sim):  # noqa: N803
    """History survives neighbour-list rebuilds and re-sorting: a run rebuilding and
    re-sorting often equals, bit for bit, one that rarely does."""
    g = (0.0, 0.0, -981.0)  # strong gravity: a pile with lasting contacts within 1500 steps
    a = box_sim(seed=5, skin=0.05e-3, sort_every=1, gravity=g, Sim=Sim)
    b = box_sim(seed=5, skin=1.5e-3, sort_every=1000, gravity=g, Sim=Sim)
    a.run(1500)
    b.run(1500)
    assert a.n_builds > 5 * b.n_builds
    assert np.count_nonzero(np.abs(a.contacts()[3]).sum(axis=1)) > 10
    for name in ("position", "velocity", "angular_velocity"):
        assert np.array_equal(by_id(a, name), by_id(b, name)), name


def test_results_do_not_depend_on_thread_count():
    import numba

    from heapflow.dem import get_threads, set_threads

    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("one thread only")
    keep = get_threads()
    out = []
    try:
        for k in (1, 2):
            set_threads(k)
            s = box_sim(seed=7)
            s.run(800)
            out.append(by_id(s))
    finally:
        set_threads(keep)
    assert np.array_equal(out[0], out[1])


def test_moving_wall_pushes_particles(Sim):  # noqa: N803
    st = State.from_arrays([[0, 0, 1e-3]], 1e-3, density=2500.0)
    wall = PlaneWall([0, 0, 0], [0, 0, 1], velocity=[0, 0, 0.1])
    sim = Sim(st, Material(), [wall], gravity=(0, 0, 0))
    sim.run(4000)
    assert wall.point[2] == pytest.approx(0.1 * sim.time)
    assert sim.state.position[0, 2] > wall.point[2] + 0.9e-3


@pytest.mark.cuda_slow
def test_bounded_wall_only_acts_inside_its_bounds(Sim):  # noqa: N803
    st = State.from_arrays([[0, 0, 2e-3], [5e-3, 0, 2e-3]], 1e-3, density=2500.0)
    plate = PlaneWall([0, 0, 0], [0, 0, 1], lo=[-2e-3, -1, -1], hi=[2e-3, 1, 1])
    sim = Sim(st, Material(), [plate])
    lowest = np.inf
    for _ in range(400):
        sim.run(40)
        lowest = min(lowest, by_id(sim)[0, 2])
    assert 0.9e-3 < lowest < 1e-3
    assert by_id(sim)[1, 2] < -1e-3
