"""Binary collisions: restitution e and duration t_c of the linear spring-dashpot law."""

import numpy as np
import pytest

from heapflow.dem import Material, PlaneWall, Simulation, State

T_C = 1e-4
E = 0.8


def _measure(sim, overlap, relvel, n_steps):
    """Step one at a time; return (restitution, contact duration) with the contact start
    and end found by linear interpolation of the overlap between samples."""
    v_in = relvel()
    ov = np.empty(n_steps)
    for i in range(n_steps):
        sim.run(1)
        ov[i] = overlap()
    touching = np.flatnonzero(ov > 0)
    assert touching.size > 0 and touching[-1] < n_steps - 1 and touching[0] > 0
    i0, i1 = touching[0], touching[-1]
    t_start = (i0 + 1) - ov[i0] / (ov[i0] - ov[i0 - 1])
    t_end = (i1 + 1) + ov[i1] / (ov[i1] - ov[i1 + 1])
    return -relvel() / v_in, (t_end - t_start) * sim.dt


def head_on(r1, r2, div, v=0.5, Sim=Simulation):  # noqa: N803
    st = State.from_arrays(
        [[0, 0, 0], [r1 + r2 + 0.5 * T_C * v, 1e-12, 0]], [r1, r2], density=2500.0,
        velocity=[[v, 0, 0], [-v, 0, 0]],
    )  # fmt: skip
    sim = Sim(st, Material(collision_time=T_C, restitution=E), gravity=(0, 0, 0),
              dt=T_C / div)
    s = sim.state

    def rows():
        return np.argsort(s.ids)

    def overlap():
        a, b = rows()
        return r1 + r2 - np.linalg.norm(s.position[a] - s.position[b])

    def relvel():
        a, b = rows()
        return s.velocity[a, 0] - s.velocity[b, 0]

    return _measure(sim, overlap, relvel, int(3 * div))


def wall_impact(r, div, v=0.5, Sim=Simulation):  # noqa: N803
    st = State.from_arrays([[0, 0, r + 0.25 * T_C * v]], r, density=2500.0, velocity=[[0, 0, -v]])
    mat = Material(collision_time=T_C, restitution=0.9, restitution_wall=E)
    sim = Sim(st, mat, [PlaneWall([0, 0, 0], [0, 0, 1])], gravity=(0, 0, 0), dt=T_C / div)
    s = sim.state
    return _measure(sim, lambda: r - s.position[0, 2], lambda: s.velocity[0, 2], int(3 * div))


CASES = {
    "equal": lambda div, Sim: head_on(1e-3, 1e-3, div, Sim=Sim),
    "unequal": lambda div, Sim: head_on(0.8e-3, 1.3e-3, div, Sim=Sim),
    "wall": lambda div, Sim: wall_impact(1e-3, div, Sim=Sim),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_restitution_and_duration_match_e_and_tc(case, Sim):  # noqa: N803
    for div, tol in ((40, 1e-2), (200, 1e-3)):
        e, tc = CASES[case](div, Sim)
        assert abs(e / E - 1) < tol, (case, div, e)
        assert abs(tc / T_C - 1) < tol, (case, div, tc)


@pytest.mark.parametrize("case", ["equal", "wall"])
def test_collision_error_is_second_order_in_dt(case, Sim):  # noqa: N803
    """Halving dt divides the restitution error by about four (second-order scheme)."""
    errs = []
    for div in (20, 40, 80):
        e, tc = CASES[case](div, Sim)
        errs.append(abs(e / E - 1) + abs(tc / T_C - 1))
    for coarse, fine in zip(errs, errs[1:], strict=False):
        assert fine < coarse / 3.0, errs


def test_time_step_above_tc_over_10_is_refused():
    from heapflow.errors import ConfigError

    st = State.from_arrays([[0, 0, 0]], 1e-3, density=2500.0)
    with pytest.raises(ConfigError, match="t_c/10"):
        Simulation(st, Material(collision_time=T_C), dt=T_C / 9)
    sim = Simulation(st, Material(collision_time=T_C))
    assert sim.dt == pytest.approx(T_C / 40)
