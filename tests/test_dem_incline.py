"""A sphere on an incline rolls without slip at (5/7) g sin(theta) when
tan(theta) < (7/2) mu_w and slides at g (sin(theta) - mu_w cos(theta)) above that."""

import math

import numpy as np
import pytest

from heapflow.dem import Material, PlaneWall, Simulation, State

G = 9.81
MU_W = 0.4
R = 1e-3


def incline_acceleration(theta_deg, Sim=Simulation):  # noqa: N803
    """Down-slope acceleration of a sphere released at rest on a plane inclined by theta
    (gravity tilted instead of the plane), from a least-squares fit of its velocity over
    20-40 ms, and its final slip velocity v - R w."""
    th = math.radians(theta_deg)
    st = State.from_arrays([[0, 0, R]], R, density=2500.0)
    sim = Sim(st, Material(friction_wall=MU_W),
              [PlaneWall([0, 0, 0], [0, 0, 1])],
              gravity=(G * math.sin(th), 0.0, -G * math.cos(th)))  # fmt: skip
    sim.run_for(0.02)
    t, v = [], []
    for _ in range(40):
        sim.run(200)
        t.append(sim.time)
        v.append(sim.state.velocity[0, 0])
    a = np.polyfit(t, v, 1)[0]
    slip = sim.state.velocity[0, 0] - R * sim.state.angular_velocity[0, 1]
    return a, slip, sim.state.velocity[0, 0]


@pytest.mark.parametrize("theta", [15.0, pytest.param(45.0, marks=pytest.mark.cuda_slow)])
def test_rolls_without_slip_below_the_friction_limit(theta, Sim):  # noqa: N803
    assert math.tan(math.radians(theta)) < 3.5 * MU_W
    a, slip, v = incline_acceleration(theta, Sim)
    assert a == pytest.approx(5.0 / 7.0 * G * math.sin(math.radians(theta)), rel=5e-3)
    assert abs(slip) < 1e-3 * v


@pytest.mark.parametrize("theta", [60.0])
def test_slides_above_the_friction_limit(theta, Sim):  # noqa: N803
    th = math.radians(theta)
    assert math.tan(th) > 3.5 * MU_W
    a, slip, v = incline_acceleration(theta, Sim)
    assert a == pytest.approx(G * (math.sin(th) - MU_W * math.cos(th)), rel=5e-3)
    assert slip > 0.1 * v
