"""Coarse-grained fields (heapflow.analysis.cg): the kernels, the continuity equation on a
DEM run, convergence to a plateau as the kernel shrinks, agreement with the paper's
binning on h, q and the fits, the flowing-layer depth, and ``heapflow analyze --cg``."""

import json
import math

import numpy as np
import pytest

from heapflow.analysis.cg import (
    CGFields,
    Kernel,
    Particles,
    analyze_run_cg,
    flowing_layer_depth,
    point_sums,
)
from heapflow.analysis.fits import fit_all
from heapflow.analysis.pipeline import analyze_run
from heapflow.analysis.synthetic import SyntheticHeap, heap_particles, write_synthetic_run
from heapflow.cli import main

D = 0.002  # particle diameter (m)
GAP = 0.012
RHO_P = 2500.0


@pytest.mark.parametrize("kind", ["gauss", "lucy"])
def test_kernel_has_unit_mass_width_w_and_its_gradient(kind):
    k = Kernel(kind, 0.001)
    c = k.cutoff
    s = (np.arange(800) + 0.5) / 800 * 2 * c - c
    X, Z = np.meshgrid(s, s, indexing="ij")
    dA = (s[1] - s[0]) ** 2
    phi = k(np.hypot(X, Z))
    assert phi.sum() * dA == pytest.approx(1.0, abs=1e-4)
    std = math.sqrt((phi * X * X).sum() * dA)
    # Lucy's cutoff makes its standard deviation exactly w; the Gaussian cut at 3 w and
    # shifted to be continuous there is 6 % narrower
    assert std == pytest.approx(k.std, rel=1e-4)
    assert k.std == pytest.approx(0.001 if kind == "lucy" else 0.000938, rel=1e-3)
    assert float(k(np.array([c * 0.999999]))[0]) < 1e-4 * float(k(np.array([0.0]))[0])
    r = np.linspace(0.05, 0.95, 7) * c
    h = 1e-9
    fd = (k(r + h) - k(r - h)) / (2 * h)
    np.testing.assert_allclose(k.dphi_dr_over_r(r) * r, fd, rtol=1e-5)


def _collapse(n_settle=1500):
    """A column of 2 mm grains collapsing in a 4 cm x 6 mm box (dam break): snapshots at
    three consecutive steps once it flows, with contacts everywhere in it."""
    from heapflow.dem import Material, Simulation, State, box_walls

    rng = np.random.default_rng(0)
    r, L, T = D / 2, 0.04, 0.006
    g = np.arange(r * 1.05, 0.015, D * 1.05), np.arange(r * 1.05, T - r, D * 1.05)
    X, Y, Z = np.meshgrid(g[0], g[1], np.arange(r * 1.05, 0.025, D * 1.05), indexing="ij")
    pos = np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])
    pos += rng.uniform(-1e-5, 1e-5, pos.shape)
    state = State.from_arrays(pos, r * rng.uniform(0.95, 1.0, len(pos)), density=RHO_P)
    sim = Simulation(state, Material(collision_time=4e-4), box_walls([0, 0, 0], [L, T, 0.03]))
    sim.run(n_settle)
    frames = []
    for _ in range(3):
        s = sim.state
        frames.append(Particles(sim.time, s.position.copy(), s.velocity.copy(),
                                s.radius.copy()))
        sim.run(1)
    return frames, L, T


@pytest.fixture(scope="module")
def collapse():
    return _collapse()


@pytest.mark.parametrize("kind", ["gauss", "lucy"])
def test_mass_balance_holds_on_a_dem_run(collapse, kind):
    """d rho/dt (central difference over two engine steps) + div(rho u) (the kernel's
    analytic gradient) = 0 at nodes farther than the cutoff from the walls."""
    (f0, f1, f2), L, T = collapse
    k = Kernel(kind, D)
    c = k.cutoff
    gx, gz = np.linspace(c, L - c, 24), np.linspace(c, 0.02, 16)
    X, Z = np.meshgrid(gx, gz, indexing="ij")
    pts = np.column_stack([X.ravel(), Z.ravel()])
    a, b = point_sums(pts, f0, k, T, RHO_P), point_sums(pts, f2, k, T, RHO_P)
    mid = point_sums(pts, f1, k, T, RHO_P, divergence=True)
    drho_dt = (b["density"] - a["density"]) / (f2.time - f0.time)
    div = mid["div_momentum"]
    rms = lambda v: float(np.sqrt(np.mean(v * v)))  # noqa: E731
    # the grains flow: both terms are far from zero (rho ~ 1400 kg/m^3, u ~ 0.1 m/s)
    assert rms(drho_dt) > 1000.0 and rms(div) > 1000.0
    residual = rms(drho_dt + div) / rms(drho_dt)
    print(f"{kind}: rms d rho/dt = {rms(drho_dt):.4g} kg/m^3/s, rms div p = {rms(div):.4g}, "
          f"relative residual = {residual:.2e}")
    assert residual < 1e-2


def _uniform_packing(phi_p=0.58, width=0.06, height=0.03, seed=1):
    pos, rad, vel = heap_particles(lambda x: np.full_like(x, height), width, GAP, D, phi_p,
                                   np.random.default_rng(seed))
    return Particles(0.0, pos, vel, rad), width, height


def test_packing_fraction_reaches_a_plateau_as_the_kernel_shrinks():
    """phi in the interior of a uniform packing (solid fraction 0.58) against w: the same
    value from 4 d down to d/2 (the plateau); below, at w = d/8, the kernel resolves single
    grains and the field is no longer a continuum."""
    frame, W, H = _uniform_packing(width=0.08, height=0.06)
    rng = np.random.default_rng(2)
    # 25 mm or more from every face: beyond the largest cutoff, 3 x 8 mm
    pts = np.column_stack([rng.uniform(0.03, 0.05, 600), rng.uniform(0.025, 0.035, 600)])
    means, stds = {}, {}
    for w in (D / 8, D / 2, D, 2 * D, 4 * D):
        phi = point_sums(pts, frame, Kernel("gauss", w), GAP, RHO_P)["packing_fraction"]
        means[w], stds[w] = float(phi.mean()), float(phi.std())
        print(f"w = {w * 1e3:.2f} mm: phi = {means[w]:.4f} +- {stds[w]:.4f}")
    plateau = [means[w] for w in (D / 2, D, 2 * D, 4 * D)]
    # 600 points: the standard error of the mean is 0.003 at w = d/2, less above
    assert max(plateau) - min(plateau) < 0.01
    assert all(abs(m - 0.58) < 0.01 for m in plateau)
    # fluctuations fall as the kernel widens; at d/8 they are of the order of phi itself
    assert stds[4 * D] < stds[2 * D] < stds[D] < stds[D / 2]
    assert stds[D / 8] > 5 * stds[D / 2] and stds[D / 8] > 0.2


def test_renormalised_kernel_keeps_a_uniform_packing_uniform_up_to_the_walls():
    frame, W, H = _uniform_packing()
    k = Kernel("gauss", 2 * D)  # wide enough to smooth out the lattice's columns
    out, floor = {}, {}
    for boundary in ("renormalise", "none"):
        r = CGFields([frame], W, GAP, k, density=RHO_P, dx=0.002, dz=0.001,
                     boundary=boundary).run().results
        z, phi = r["z"], r["packing_fraction"][0]
        out[boundary] = phi[:, (z > 0.012) & (z < 0.018)].mean(axis=1)  # profile in x
        floor[boundary] = phi[10:20].mean(axis=0)  # profile in z, x = 20-40 mm
    ren, raw = out["renormalise"], out["none"]
    print("phi at the side walls, plain:", raw[[0, -1]], "renormalised:", ren[[0, -1]],
          "at the floor:", floor["none"][0], floor["renormalise"][0])
    # first nodes 1 mm from the side walls and 0.5 mm above the floor: half the kernel lies
    # outside the box, and the plain sums fall well below the bulk value; renormalised,
    # they stay within 3x the interior profile's scatter (0.005) of it
    for plain, fixed in ((raw[0], ren[0]), (raw[-1], ren[-1]),
                         (floor["none"][0], floor["renormalise"][0])):
        assert plain < 0.7 * 0.58
        assert abs(fixed - 0.58) < 0.015
    np.testing.assert_allclose(ren[8:-8], raw[8:-8], rtol=1e-12)  # factor 1 in the interior


def test_flowing_layer_depth_of_an_exponential_profile():
    z = 0.0005 * (np.arange(80) + 0.5)
    h, depth, us = np.array([0.03, 0.025]), 0.006, np.array([0.2, -0.1])
    u = us[:, None] * np.exp(-(h[:, None] - z) / depth)
    delta = flowing_layer_depth(u, z, h, fraction=0.1)
    # linear interpolation of an exponential over 0.5 mm nodes: 1e-3 of delta
    np.testing.assert_allclose(delta, depth * np.log(10), rtol=1e-3)
    # no velocity above the surface: u_s is the last node's, 0.25 mm below h
    u[z[None, :] > h[:, None]] = np.nan
    delta = flowing_layer_depth(u, z, h, fraction=0.1)
    np.testing.assert_allclose(delta, depth * np.log(10) + 0.00025, rtol=1e-3)
    # a column at rest has no flowing layer
    assert np.isnan(flowing_layer_depth(u * 1e-4, z, h)).all()


SMALL = SyntheticHeap(W=0.1, C=0.117 * (0.1 / 0.69) ** 2, h_wall=0.02)


def test_flowing_layer_depth_converges_as_the_kernel_shrinks(tmp_path):
    """CG delta on a heap whose grains move with u = u_s exp(-(h - z)/6 mm): delta(w)
    approaches 6 mm ln 10 = 13.8 mm as w shrinks (the smeared surface lowers u(h) by an
    amount of order w), and the steps between halvings shrink."""
    rd = write_synthetic_run(tmp_path / "run", SMALL, [0.0], fields=False,
                             snapshot_times=[0.0], feed_zone_width=0.02, depth=0.006)
    true = 0.006 * np.log(10)
    got = []
    for w in (4 * D, 2 * D, D, D / 4):
        ds = analyze_run_cg(rd, kernel_width=w, window=None)
        sel = (ds.x.values > 0.02) & (ds.x.values < 0.08)
        got.append(float(np.nanmedian(ds.flowing_layer_depth.values[:, sel])))
    err = np.abs(np.array(got) - true)
    print("delta(w = 4d, 2d, d, d/4) =", [f"{g * 1e3:.2f} mm" for g in got],
          f"true {true * 1e3:.2f} mm")
    assert np.all(np.diff(err) < 0)
    assert err[-1] < 0.04 * true


HEAP = SyntheticHeap(W=0.2, C=0.117 * (0.2 / 0.69) ** 2, h_wall=0.02)
TIMES = [-0.4, -0.2, 0.0, 0.3, 0.8, 1.5, 2.5, 3.5, 4.5, 6.0, 8.0, 10.0]


@pytest.fixture(scope="module")
def heap_run(tmp_path_factory):
    return write_synthetic_run(tmp_path_factory.mktemp("cg") / "run", HEAP, TIMES,
                               fields=False, snapshot_times=TIMES, feed_zone_width=0.02)


@pytest.fixture(scope="module")
def both(heap_run):
    return analyze_run(heap_run, window=None), analyze_run_cg(heap_run, "gauss", window=None)


def test_binning_and_cg_agree_on_h_q_and_the_fits(both):
    b, c = both
    x, t = b.x_surface.values, b.t.values
    _, h_true, _, _ = HEAP.fields(x, t)
    hb = b.surface_height_fine.values
    hc = c.surface_height.interp(x=x).values
    inner = (x > 0.005) & (x < HEAP.W - 0.005)
    dh = (hc - hb)[:, inner]
    print(f"h: CG - bins mean {np.nanmean(dh) * 1e3:.3f} mm, rms "
          f"{np.sqrt(np.nanmean(dh**2)) * 1e3:.3f} mm; rms error bins "
          f"{np.sqrt(np.nanmean((hb - h_true)[:, inner] ** 2)) * 1e3:.3f} mm, CG "
          f"{np.sqrt(np.nanmean((hc - h_true)[:, inner] ** 2)) * 1e3:.3f} mm")
    # both within the lattice noise of the true surface, and CG no worse than bins
    assert np.sqrt(np.nanmean(dh**2)) < D / 4 and abs(np.nanmean(dh)) < 0.1e-3
    xq = b.x.values
    q_true, _, _, _ = HEAP.fields(xq, t)
    qc = c.flux.interp(x=xq).values
    rms = lambda v: float(np.sqrt(np.nanmean(v * v))) / q_true.max()  # noqa: E731
    rel_b, rel_c = rms(b.flux.values - q_true), rms(qc - q_true)
    print(f"q: rms error / q_max bins {rel_b:.4f}, CG {rel_c:.4f}; rms CG - bins "
          f"{rms(qc - b.flux.values):.4f}; phi_bar bins {b.attrs['phi_bar']:.4f}, CG "
          f"{c.attrs['phi_bar']:.4f}")
    # CG on 5 mm columns is no noisier than the 10 mm bins, and the two differ by no
    # more than their own errors
    assert rel_c <= rel_b and rms(qc - b.flux.values) < rel_b + rel_c
    assert c.attrs["phi_bar"] == pytest.approx(b.attrs["phi_bar"], abs=0.005)
    fb, fc = fit_all(b), fit_all(c)
    for key in ("A", "B"):
        hw = [0.5 * (f[key]["ci"][1] - f[key]["ci"][0]) for f in (fb, fc)]
        diff = abs(fc[key]["value"] - fb[key]["value"])
        print(f"{key}: bins {fb[key]['value']:.5f}, CG {fc[key]['value']:.5f}, "
              f"CI half-widths {hw[0]:.5f}, {hw[1]:.5f}")
        assert diff < math.hypot(*hw)
    for key in ("a_1", "a_w", "a_2"):
        print(f"{key}: bins {fb[key]['value']:.3f}, CG {fc[key]['value']:.3f} deg")
        assert fc[key]["value"] == pytest.approx(fb[key]["value"], abs=0.2)


def test_cg_dataset_variables_units_and_velocity(both):
    _, c = both
    for name, unit in (("density", "kg m-3"), ("packing_fraction", "1"),
                       ("velocity_x", "m/s"), ("velocity_z", "m/s"),
                       ("kinetic_stress_xx", "Pa"), ("kinetic_stress_xz", "Pa"),
                       ("kinetic_stress_zz", "Pa"), ("granular_temperature", "m2 s-2"),
                       ("surface_height", "m"), ("flux", "m^2/s"),
                       ("flowing_layer_depth", "m")):
        assert c[name].attrs["units"] == unit, name
    assert c.attrs["cg_kernel"] == "gauss" and c.attrs["cg_width"] == pytest.approx(D)
    assert c.attrs["cg_cutoff"] == pytest.approx(3 * D)
    # rho = rho_p phi wherever there is mass; the fixture's grains move along x only,
    # with no velocity fluctuation across a kernel but the shear of the profile
    rho, phi = c.density.values, c.packing_fraction.values
    np.testing.assert_allclose(rho, RHO_P * phi, rtol=1e-12)
    assert np.nanmax(np.abs(c.velocity_z.values)) == 0.0
    assert np.all(c.kinetic_stress_zz.values == 0.0)
    assert np.nanmax(c.kinetic_stress_xx.values) > 0.0
    # T_g >= 0 up to the rounding of sum m v v phi - rho V V
    tg = c.granular_temperature.values
    assert np.nanmin(tg) >= -1e-12 * float(np.nanmax(c.velocity_x.values ** 2))
    assert np.nanmax(tg) > 0.0


def test_analyze_cli_cg_then_fit(tmp_path, capsys):
    times = [-0.2, 0.0, 0.3, 0.6]
    rd = write_synthetic_run(tmp_path / "run", SMALL, times, fields=False,
                             snapshot_times=times, feed_zone_width=0.02)
    nc = tmp_path / "cg.nc"
    assert main(["analyze", str(rd), "-o", str(nc), "--quiet", "--window", "0.01",
                 "--cg", "lucy", "--cg-width", "3 mm"]) == 0
    assert "wrote" in capsys.readouterr().out
    import xarray as xr

    with xr.open_dataset(nc) as ds:
        assert ds.attrs["cg_kernel"] == "lucy"
        assert ds.attrs["cg_width"] == pytest.approx(0.003)
        assert ds.attrs["cg_cutoff"] == pytest.approx(0.003 * math.sqrt(56 / 5))
        assert {"density", "granular_temperature", "flowing_layer_depth"} <= set(ds)
        assert ds.sizes["t"] == len(times)
        q, _, _, _ = SMALL.fields(ds.x.values, ds.t.values)
        sel = (ds.x.values > 0.01) & (ds.x.values < 0.09)
        assert np.abs(ds.flux.values - q)[:, sel].max() < 0.1 * q.max()
    assert main(["fit", str(nc), "--json"]) == 0
    fit = json.loads(capsys.readouterr().out)
    assert np.isfinite(fit["a_1"]["value"])
    assert main(["analyze", str(rd), "-o", str(nc), "--cg", "cubic"]) != 0
    assert "cg kernel: one of gauss, lucy" in capsys.readouterr().err


def test_cg_ensemble_of_several_runs(tmp_path, capsys):
    """--cg over several runs: the CG sums are averaged over the runs before the surface,
    flux and derived fields are formed; two copies of one run give that run's fields."""
    from heapflow.analysis.cg import analyze_runs_cg

    times = [-0.2, 0.0, 0.3, 0.6]
    runs = [write_synthetic_run(tmp_path / f"run{s}", SMALL, times, fields=False,
                                snapshot_times=times, feed_zone_width=0.02, seed=s)
            for s in (1, 2)]
    one = analyze_run_cg(runs[0], "gauss", window=None)
    same = analyze_runs_cg([runs[0], runs[0]], "gauss", window=None)
    for name in ("density", "packing_fraction", "velocity_x", "surface_height", "flux"):
        np.testing.assert_allclose(same[name].values, one[name].values, rtol=1e-12,
                                   equal_nan=True, err_msg=name)
    assert same.attrs["n_runs"] == 2
    two = analyze_runs_cg(runs, "gauss", window=None)
    other = analyze_run_cg(runs[1], "gauss", window=None)
    mean_rho = 0.5 * (one.density.values + other.density.values)
    nz = min(mean_rho.shape[2], two.density.shape[2])
    np.testing.assert_allclose(two.density.values[:, :, :nz], mean_rho[:, :, :nz], rtol=1e-12)
    nc = tmp_path / "ens.nc"
    assert main(["analyze", str(runs[0]), str(runs[1]), "--cg", "gauss", "--window", "0.01",
                 "-o", str(nc), "--quiet"]) == 0
    assert "from 2 run(s)" in capsys.readouterr().out


def test_cg_refuses_frames_without_vy_or_vz():
    """A dump without vy or vz columns gives frames whose missing velocities are unknown:
    the CG momentum and kinetic stress would be wrong, so --cg says so."""
    from heapflow.analysis.base import Frame
    from heapflow.errors import DataFileError

    pos = np.array([[0.01, 0.003, 0.001], [0.02, 0.003, 0.001]])
    fr = Frame.from_columns(0.0, pos, np.zeros(2), np.full(2, 0.001))
    assert not fr.has_velocity_z and fr.velocity_z is None
    with pytest.raises(DataFileError, match="no vy or vz"):
        CGFields([fr], 0.04, 0.006, Kernel("gauss", 0.002)).run()
    ok = Frame.from_columns(0.0, pos, np.zeros(2), np.full(2, 0.001), velocity_z=np.zeros(2),
                            velocity_y=np.zeros(2))
    assert CGFields([ok], 0.04, 0.006, Kernel("gauss", 0.002)).run().results.t.size == 1
