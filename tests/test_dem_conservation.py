"""Conservation laws: energy of an elastic frictionless dense gas, momentum of a
frictional cluster without walls or gravity."""

import numpy as np
import pytest

from conftest import simulation_class
from heapflow.dem import Material, Simulation, State, box_walls


def gas(n_side, spacing, r, seed, v_rms, material, walls=True, Sim=Simulation):  # noqa: N803
    rng = np.random.default_rng(seed)
    g = (np.mgrid[0:n_side, 0:n_side, 0:n_side].reshape(3, -1).T + 0.5) * spacing
    rad = r * (1 + 0.1 * rng.uniform(-1, 1, len(g)))
    vel = rng.normal(0, v_rms, (len(g), 3))
    vel -= vel.mean(axis=0)
    st = State.from_arrays(g, rad, density=2500.0, velocity=vel)
    box = box_walls([0, 0, 0], [n_side * spacing] * 3) if walls else []
    return Sim(st, material, box, gravity=(0, 0, 0))


@pytest.mark.slow
def test_elastic_frictionless_gas_conserves_energy():
    """e = 1, mu = 0: total (kinetic + spring) energy constant to 1e-4 over 10^4 t_c."""
    mat = Material(restitution=1.0, friction=0.0, friction_wall=0.0)
    sim = gas(5, 3.0e-3, 1e-3, seed=1, v_rms=0.5, material=mat)  # solid fraction ~0.155
    e0 = sim.energy()["total"]
    n_tc = 10_000
    steps = int(round(n_tc * mat.collision_time / sim.dt))
    worst = 0.0
    collisions = 0
    for _ in range(100):
        sim.run(steps // 100)
        worst = max(worst, abs(sim.energy()["total"] / e0 - 1))
        collisions += sim.contacts()[0].size
    assert collisions > 50  # it is a gas with collisions going on
    assert sim.time >= n_tc * mat.collision_time * (1 - 1e-9)
    assert worst < 1e-4, worst


#: Cluster size (per side) and steps per engine (the CUDA simulator's are fewer).
CLUSTERS = {"numba": (5, 4000), "cuda": (3, 500)}


def test_momentum_is_conserved_to_round_off_without_walls_and_gravity(engine):
    mat = Material(restitution=0.8, friction=0.4)
    side, steps = CLUSTERS[engine]
    sim = gas(side, 2.25e-3, 1e-3, seed=2, v_rms=0.5, material=mat, walls=False,
              Sim=simulation_class(engine))
    s = sim.state
    p0 = s.momentum()
    scale = float(np.sum(s.mass * np.linalg.norm(s.velocity, axis=1)))
    sim_v0 = s.velocity.copy()
    sim.run(steps)
    assert np.all(np.abs(s.momentum() - p0) < 1e-12 * scale), (s.momentum() - p0) / scale
    # collisions happened: they dissipated energy and, through friction, made spin
    ke0 = 0.5 * float(np.sum(s.mass * np.einsum("ij,ij->i", sim_v0, sim_v0)))
    assert s.kinetic_energy() < 0.95 * ke0
    assert np.abs(s.angular_velocity).max() > 1.0
