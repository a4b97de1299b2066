"""Oblique impacts of a sphere on a wall: rebound velocities and spin follow the linear
spring + Coulomb (Cundall-Strack) single-contact model, in the sticking and the sliding
regime, compared with an independent high-resolution integration of the contact
equations."""

import math

import numpy as np
import pytest
from numba import njit

from heapflow.dem import Material, PlaneWall, Simulation, State

R = 1e-3
RHO = 2500.0
T_C = 1e-4
E = 0.8
MU = 0.4
V = 0.5


@njit(cache=True)
def reference_impact(theta, n_sub):
    """Semi-implicit Euler, dt = t_c / n_sub, of one sphere-wall contact in the x-z plane
    (wall normal z): returns (v_x, v_z, w_y) after the contact."""
    m = RHO * 4.0 / 3.0 * math.pi * R**3
    inertia = 0.4 * m * R * R
    le = math.log(E)
    kn = m * (math.pi**2 + le * le) / T_C**2
    gn = -2.0 * m * le / T_C
    kt = 2.0 / 7.0 * kn
    dt = T_C / n_sub
    z = R
    vx = V * math.sin(theta)
    vz = -V * math.cos(theta)
    w = 0.0
    xi = 0.0
    while True:
        z += vz * dt
        delta = R - z
        if delta <= 0.0:
            break
        fn = kn * delta - gn * vz
        xi += (vx - R * w) * dt
        ft = -kt * xi
        lim = MU * abs(fn)
        if abs(ft) > lim:
            ft = math.copysign(lim, ft)
            xi = -ft / kt
        vz += fn / m * dt
        vx += ft / m * dt
        w += -R * ft / inertia * dt
    return vx, vz, w


def engine_impact(theta, div, Sim=Simulation):  # noqa: N803
    st = State.from_arrays([[0, 0, R + 0.3 * T_C * V]], R, density=RHO,
                           velocity=[[V * math.sin(theta), 0, -V * math.cos(theta)]])  # fmt: skip
    mat = Material(collision_time=T_C, restitution=E, friction_wall=MU)
    sim = Sim(st, mat, [PlaneWall([0, 0, 0], [0, 0, 1])], gravity=(0, 0, 0), dt=T_C / div)
    sim.run(3 * div)
    s = sim.state
    assert s.position[0, 2] > R  # the contact is over
    return s.velocity[0, 0], s.velocity[0, 2], s.angular_velocity[0, 1]


ANGLES = [5.0, 20.0, 35.0, 50.0, 65.0, 80.0]


def test_oblique_rebound_matches_single_contact_model(Sim):  # noqa: N803
    """Tangential and normal rebound velocity and spin within 0.3% of V (V/R for the spin)
    at dt = t_c/40 and 0.1% at t_c/200, at every angle; the worst error shrinks with dt.
    (Switching between sticking and sliding inside a step leaves a small first-order
    term, about 0.1 dt/t_c.)"""
    worst = {}
    for div, tol in ((40, 3e-3), (200, 1e-3)):
        worst[div] = 0.0
        for deg in ANGLES:
            th = math.radians(deg)
            ref = np.array(reference_impact(th, 40_000))
            got = np.array(engine_impact(th, div, Sim))
            err = np.abs(got - ref) / np.array([V, V, V / R])
            assert np.all(err < tol), (div, deg, got, ref, err)
            worst[div] = max(worst[div], err.max())
    assert worst[200] < worst[40] / 2


def test_sticking_and_sliding_regimes(Sim):  # noqa: N803
    """Small angles: the tangential spring reverses the contact-point velocity (sticking).
    Large angles, tan(theta) > 7/2 mu (1 + e): gross sliding, the tangential velocity drops
    by about mu (1 + e) V cos(theta) (Coulomb over the whole contact)."""
    th = math.radians(5.0)
    vx, vz, w = engine_impact(th, 40, Sim)
    slip_in = V * math.sin(th)
    assert (vx - R * w) / slip_in < -0.3
    th = math.radians(80.0)
    assert math.tan(th) > 3.5 * MU * (1 + E)
    vx, vz, w = engine_impact(th, 40, Sim)
    drop = V * math.sin(th) - vx
    assert drop == pytest.approx(MU * (1 + E) * V * math.cos(th), rel=0.05)
    assert vx - R * w > 0  # still slipping forwards when it leaves
    # the spin follows from the same tangential impulse: I w = R m (v_t,in - v_t,out)
    m = RHO * 4 / 3 * math.pi * R**3
    assert 0.4 * m * R * R * w == pytest.approx(R * m * drop, rel=1e-9)
