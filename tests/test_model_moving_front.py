"""Moving-boundary diffusion model (Eqs. 3-6): similarity solution, scheme convergence after
arrival, mass balance, late-time state."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from heapflow.feed import step_feed
from heapflow.model import (
    front_slope,
    similarity_cumulative_flux,
    similarity_flux,
    similarity_surface_deviation,
    solve,
    wall_arrival_time,
    wedge_constant,
)
from heapflow.model.diffusion import diffuse_fixed_ends
from heapflow.model.grid import Grid
from heapflow.model.series import dirichlet_series, sine_coefficients

W, A, Q1, Q2, A1, AW = 0.69, 0.028, 11e-4, 35e-4, 27.9, 29.7
DQ = Q2 - Q1
C = wedge_constant(Q1, Q2, A1, AW)
TW = wall_arrival_time(W, C)
H_SCALE = W * (math.tan(math.radians(AW)) - math.tan(math.radians(A1)))


def test_eq6_matches_a_direct_solution_of_eq5_on_the_moving_domain():
    """Solve dq/dt = A q_xx on 0 < x < sqrt(C t) directly (Landau transform xi = x / x_f,
    started at t0 = 1e-4 s from a *linear* profile, not from Eq. 6) and compare with Eq. 6."""
    n = 400
    xi = np.linspace(0.0, 1.0, n + 1)
    d = xi[1]

    def rhs(t, u):
        q = np.concatenate([[DQ], u, [0.0]])
        qxx = (q[2:] - 2 * q[1:-1] + q[:-2]) / d**2
        qx = (q[2:] - q[:-2]) / (2 * d)
        return (A / (C * t)) * qxx + xi[1:-1] / (2 * t) * qx

    from scipy.sparse import diags

    def jac(t, u):
        lo = A / (C * t) / d**2 - xi[2:-1] / (2 * t) / (2 * d)
        up = A / (C * t) / d**2 + xi[1:-2] / (2 * t) / (2 * d)
        return diags([lo, np.full(n - 1, -2 * A / (C * t) / d**2), up], [-1, 0, 1])

    u0 = DQ * (1.0 - xi[1:-1])
    t_out = [0.25, 1.0, 3.5]
    sol = solve_ivp(rhs, (1e-4, 3.5), u0, method="BDF", jac=jac, t_eval=t_out,
                    rtol=1e-10, atol=1e-14)
    assert sol.success
    for j, t in enumerate(t_out):
        x = xi[1:-1] * math.sqrt(C * t)
        err = np.abs(sol.y[:, j] - similarity_flux(x, t, DQ, A, C)).max() / DQ
        assert err < 2e-5, (t, err)
    # the profile really moves: at t = 0.25 s, Eq. 6 is zero beyond sqrt(C t)
    assert similarity_flux(0.2, 0.25, DQ, A, C) == 0.0
    assert similarity_flux(0.1, 0.25, DQ, A, C) > 0.0


def test_closed_form_surface_obeys_eq4_and_the_cumulative_flux():
    t = 2.0
    x = np.linspace(0.0, 0.95 * math.sqrt(C * t), 4001)
    h = similarity_surface_deviation(x, t, DQ, A, C)
    cum = similarity_cumulative_flux(x, t, DQ, A, C)
    assert np.abs(-np.gradient(cum, x)[1:-1] - h[1:-1]).max() < 1e-7 * np.abs(h).max()
    e = 1e-5
    dhdt = (similarity_surface_deviation(x, t + e, DQ, A, C)
            - similarity_surface_deviation(x, t - e, DQ, A, C)) / (2 * e)
    dqdx = np.gradient(similarity_flux(x, t, DQ, A, C), x)
    assert np.abs(dhdt + dqdx)[1:-1].max() < 1e-6 * np.abs(dqdx).max()
    # dh/dx + q/A is frozen behind the front at its value there, s_f
    frozen = np.gradient(h, x) + similarity_flux(x, t, DQ, A, C) / A
    assert np.abs(frozen[1:-1] / front_slope(DQ, A, C) - 1.0).max() < 1e-4


def _after_arrival(nx, dt, taus):
    g = Grid(W, nx)
    y = g.nodes
    q0 = similarity_flux(y, TW, DQ, A, C)
    q0[0], q0[-1] = DQ, 0.0
    cum0 = similarity_cumulative_flux(y, TW, DQ, A, C)
    run = diffuse_fixed_ends(q0, cum0, g.node_spacing, A, TW, TW + np.asarray(taus),
                             dt_max=dt, dt_first=dt, growth=0.0)
    return g, q0, cum0, run


def test_space_convergence_order_after_arrival():
    """Against the exact Fourier series: observed order >= 1.9 in q~ and in h~."""
    taus = [2.0, 5.0]
    coeffs = sine_coefficients(lambda x: similarity_flux(x, TW, DQ, A, C), W, DQ, 200)
    errs = []
    for nx in (16, 32, 64):
        g, _, cum0, run = _after_arrival(nx, 2e-3, taus)
        e = []
        for j, tau in enumerate(taus):
            q, dcum = dirichlet_series(g.nodes, tau, W, A, DQ, coeffs)
            e.append(np.abs(g.centre_values(run.out_q[j] - q)).max() / DQ)
            e.append(np.abs(g.bin_means_from_cum(run.out_cum[j] - cum0 - dcum)).max() / H_SCALE)
        errs.append(e)
    errs = np.array(errs)
    order = np.log2(errs[:-1] / errs[1:])
    assert np.all(order >= 1.9), order


def test_time_convergence_order_after_arrival():
    """Against the exact-in-time solution of the same spatial grid (matrix exponential):
    observed order >= 1.9 for q~ and h~ (Crank-Nicolson with backward-Euler start)."""
    taus = [2.0, 5.0]
    nx = 16
    errs = []
    for dt in (0.2, 0.1, 0.05):
        g, q0, cum0, run = _after_arrival(nx, dt, taus)
        m = g.nodes.size - 2
        d = g.node_spacing
        lap = (np.diag(np.full(m, -2.0)) + np.diag(np.ones(m - 1), 1)
               + np.diag(np.ones(m - 1), -1)) * A / d**2
        forcing = np.zeros(m)
        forcing[0] = A / d**2 * DQ
        q_star = -np.linalg.solve(lap, forcing)
        e = []
        for j, tau in enumerate(taus):
            prop = expm(lap * tau)
            q_exact = q_star + prop @ (q0[1:-1] - q_star)
            cum_exact = cum0.copy()
            cum_exact[1:-1] += q_star * tau + np.linalg.solve(lap, (prop - np.eye(m))
                                                              @ (q0[1:-1] - q_star))
            cum_exact[0] += DQ * tau
            e.append(np.abs(run.out_q[j][1:-1] - q_exact).max() / DQ)
            e.append(np.abs(g.bin_means_from_cum(run.out_cum[j] - cum_exact)).max() / H_SCALE)
        errs.append(e)
    errs = np.array(errs)
    order = np.log2(errs[:-1] / errs[1:])
    assert np.all(order >= 1.9), order


def test_fig3_case_is_accurate_to_1e4_with_defaults():
    """The default settings reproduce the exact solution to 1e-4 in normalised profiles."""
    times = np.array([0.25, 0.75, 2.0, 3.8, 6.5, 9.8])
    ds = solve("moving-front", width=W, feed=(Q1, Q2), alpha1=A1, alpha_w=AW, A=A,
               times=times)
    g = Grid(W, ds.sizes["x"])
    coeffs = sine_coefficients(lambda x: similarity_flux(x, TW, DQ, A, C), W, DQ, 200)
    cum_w = similarity_cumulative_flux(g.nodes, TW, DQ, A, C)
    for j, t in enumerate(times):
        if t <= TW:
            q = similarity_flux(g.nodes, t, DQ, A, C)
            cum = similarity_cumulative_flux(g.nodes, t, DQ, A, C)
        else:
            q, dcum = dirichlet_series(g.nodes, t - TW, W, A, DQ, coeffs)
            cum = cum_w + dcum
        assert np.abs(ds.q_dev.values[j] - g.centre_values(q)).max() / DQ < 1e-4
        assert np.abs(ds.h_dev.values[j] - g.bin_means_from_cum(cum)).max() / H_SCALE < 1e-4


@pytest.mark.parametrize(
    "q1,q2,a1,aw,ramp",
    [(11e-4, 35e-4, 27.9, 29.7, 0.0), (35e-4, 11e-4, 30.0, 28.3, 0.0),
     (11e-4, 69e-4, 27.9, 31.0, 0.2)],
)
def test_heap_area_balance_at_every_output_time(q1, q2, a1, aw, ramp):
    """Integral of h~ over [0, W] = (q2 - q1) (t - t_step) to 1e-8 relative, before and after
    arrival, for both signs and with the paper's 0.2 s ramp."""
    times = np.array([0.3, 1.0, 2.5, 4.0, 7.0, 15.0])
    feed = step_feed(q1, q2, t_change=0.1, ramp=ramp)
    ds = solve("moving-front", width=W, feed=feed, alpha1=a1, alpha_w=aw, A=A, times=times)
    t_step = ds.attrs["t_step"]
    assert t_step == pytest.approx(0.1 + ramp / 2)
    area = (ds.h_dev.sum("x") * (W / ds.sizes["x"])).values  # h_dev holds bin means
    expected = (q2 - q1) * (times - t_step)
    assert np.all(np.abs(area / expected - 1.0) < 1e-8)
    assert ds.attrs["t_wall"] < times[-1] - t_step  # both regimes were covered


def test_late_time_flux_tends_to_the_linear_profile():
    ds = solve("moving-front", width=W, feed=(Q1, Q2), alpha1=A1, alpha_w=AW, A=A,
               times=[6.0, 40.0])
    target = DQ * (1.0 - ds.x.values / W)
    err = np.abs(ds.q_dev.values - target).max(axis=1) / DQ
    assert err[0] > 1e-2  # still relaxing at 6 s
    assert err[1] < 1e-6
    # the steady shape rises uniformly at q~2 / W
    ds2 = solve("moving-front", width=W, feed=(Q1, Q2), alpha1=A1, alpha_w=AW, A=A,
                times=[40.0, 50.0])
    rise = (ds2.h_dev.values[1] - ds2.h_dev.values[0]) / 10.0
    assert np.abs(rise / (DQ / W) - 1.0).max() < 1e-6


def test_late_time_mean_slope_includes_the_frozen_front_slope():
    """tan a(inf) = tan a_1 + q~2 / (2A) - s_f: the front's slope stays in the surface."""
    ds = solve("moving-front", width=W, feed=(Q1, Q2), alpha1=A1, alpha_w=AW, A=A,
               times=[60.0], nx=276)
    predicted = math.tan(math.radians(A1)) + DQ / (2 * A) - front_slope(DQ, A, C)
    assert math.tan(math.radians(float(ds.mean_slope[0]))) == pytest.approx(predicted,
                                                                             abs=2e-5)
    assert ds.mean_slope.values[0] > AW  # and steeper than the wedge


def test_front_and_slope_history_are_consistent():
    ds = solve("moving-front", width=W, feed=(Q1, Q2), alpha1=A1, alpha_w=AW, A=A)
    assert np.all(np.diff(ds.x_front_history.values) >= 0)
    assert ds.x_front_history.values[-1] == pytest.approx(W)
    assert ds.mean_slope_history.values[0] == pytest.approx(A1)
    np.testing.assert_allclose(ds.x_front.values, np.minimum(np.sqrt(C * ds.t.values), W))
    # mean slope at an output time equals the history at that time
    hist = dict(zip(ds.t_history.values.round(12), ds.mean_slope_history.values, strict=True))
    for t, a in zip(ds.t.values, ds.mean_slope.values, strict=True):
        if round(t, 12) in hist:
            assert hist[round(t, 12)] == pytest.approx(a, abs=1e-12)
