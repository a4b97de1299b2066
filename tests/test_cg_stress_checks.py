"""Checks of the coarse-grained contact stress (issue 30): on a column of 180 spheres
settled in a 2 cm x 6 mm box with frictionless walls, the stress balances gravity
(div sigma + rho g = 0 to the kernel's accuracy), is symmetric, carries the weight above
(sigma_zz = g int rho dz = rho_p phi g depth) and keeps its plateau as the kernel shrinks;
our engine's contact list is LAMMPS's for the same state; the rheology fields."""

import math

import numpy as np
import pytest
import xarray as xr

from heapflow.analysis.cg import Kernel, Particles, line_quadrature, point_sums
from heapflow.analysis.rheology import RheologyPoints, fit_mu_of_i, mu_of_i, overburden, shear_rate

G = 9.81
RHO_P = 2500.0


@pytest.fixture(scope="module")
def column():
    from test_contact_stress import settled_column

    sim, W, T = settled_column(2)
    st = sim.state
    ia, ib, f = sim.contact_forces()
    frame = Particles(0.0, st.position, st.velocity, st.radius, ids=st.ids,
                      contacts={"ids_a": ia, "ids_b": ib, "force": f})
    return frame, W, T, st


def interior(frame, W, kernel, n=9):
    """Nodes whose kernel reaches no particle touching an end wall or the floor, below
    the top layer."""
    c, rmax = kernel.cutoff, float(np.max(frame.radius))
    top = float(np.max(frame.position[:, 2] + frame.radius))
    xs = np.linspace(c + rmax, W - c - rmax, n)
    zs = np.linspace(c + rmax, top - 0.004, n)
    X, Z = np.meshgrid(xs, zs, indexing="ij")
    return np.column_stack([X.ravel(), Z.ravel()]), X.shape


def balance_residual(frame, W, T, kernel, h=5e-5):
    """rms of (d s_zx/dx + d s_zz/dz + rho g, d s_xx/dx + d s_xz/dz) at the interior nodes
    over the rms of rho g (compression positive s; s_ab = f_a b_b: a is the force's
    component, the divergence runs over b), by centred differences of step h."""
    pts, _ = interior(frame, W, kernel)
    S = {k: point_sums(pts + np.array(d), frame, kernel, T, RHO_P)
         for k, d in (("0", (0, 0)), ("x+", (h, 0)), ("x-", (-h, 0)), ("z+", (0, h)),
                      ("z-", (0, -h)))}

    def d(name, axis):
        return (S[axis + "+"][name] - S[axis + "-"][name]) / (2 * h)

    rho_g = S["0"]["density"] * G
    rz = d("contact_stress_zx", "x") + d("contact_stress_zz", "z") + rho_g
    rx = d("contact_stress_xx", "x") + d("contact_stress_xz", "z")
    scale = math.sqrt(np.mean(rho_g**2))
    return math.sqrt(np.mean(rz**2)) / scale, math.sqrt(np.mean(rx**2)) / scale, S["0"]


def net_force_share(frame, st, W) -> float:
    """rms over the particles off the end walls and floor of |sum of contact forces +
    weight| / weight: how far the 'settled' column is from rest (the floor of the
    balance check)."""
    idx = {int(i): k for k, i in enumerate(st.ids)}
    c = frame.contacts
    F = np.zeros((len(st.ids), 3))
    np.add.at(F, [idx[int(i)] for i in c["ids_a"]], c["force"])
    np.add.at(F, [idx[int(i)] for i in c["ids_b"]], -c["force"])
    F[:, 2] -= st.mass * G
    x, z, r = st.position[:, 0], st.position[:, 2], st.radius
    free = (x > r) & (x < W - r) & (z > r)
    return float(np.sqrt(np.mean((np.hypot(F[free, 0], F[free, 2]) / (st.mass[free] * G))**2)))


def test_the_line_integral_takes_more_points_for_a_narrow_kernel():
    assert len(line_quadrature(0.0022, 0.002)[0]) == 4
    assert len(line_quadrature(0.0022, 0.0005)[0]) == 14
    assert len(line_quadrature(0.1, 0.0005)[0]) == 24
    s, w = line_quadrature(0.002, 0.001)
    assert w.sum() == pytest.approx(1.0) and np.all((s > 0) & (s < 1))


@pytest.mark.slow
def test_the_contact_stress_balances_gravity(column):
    frame, W, T, st = column
    floor = net_force_share(frame, st, W)
    assert floor < 0.006  # measured 0.0032: the column is at rest to that share
    # measured (z, x): lucy w = 1 mm 6.9e-4, 8.5e-4; gauss w = 1 mm 5.1e-3, 5.8e-3 (its
    # derivative jumps at the cutoff); gauss w = 0.5 mm 1.3e-2, 1.2e-2
    for kind, w, tol in (("lucy", 1e-3, 2.5e-3), ("gauss", 1e-3, 1.2e-2),
                         ("gauss", 5e-4, 3e-2)):
        rz, rx, _ = balance_residual(frame, W, T, Kernel(kind, w))
        assert rz < tol and rx < tol, (kind, w, rz, rx)


@pytest.mark.slow
def test_the_stress_is_symmetric_and_carries_the_weight(column):
    frame, W, T, _ = column
    k = Kernel("gauss", 1e-3)
    pts, shape = interior(frame, W, k)
    s = point_sums(pts, frame, k, T, RHO_P)
    p = 0.5 * (s["contact_stress_xx"] + s["contact_stress_zz"])
    asym = s["contact_stress_xz"] - s["contact_stress_zx"]
    # at rest no particle turns: the antisymmetric part is the kernel's smearing of zero
    # torques; measured 1.6 % of p
    assert math.sqrt(np.mean(asym**2)) < 0.04 * math.sqrt(np.mean(p**2))
    # sigma_zz against the overburden g int rho dz, on node columns through the interior
    # (the walls are frictionless: nothing else holds the weight)
    zcol = np.arange(0.5e-4, float(np.max(frame.position[:, 2])) + k.cutoff, 1e-4)
    xs = np.unique(pts[:, 0])
    X, Z = np.meshgrid(xs, zcol, indexing="ij")
    sc = point_sums(np.column_stack([X.ravel(), Z.ravel()]), frame, k, T, RHO_P)
    ds = xr.Dataset({"density": (("x", "z"), sc["density"].reshape(X.shape))},
                    coords={"x": xs, "z": zcol})
    ob = overburden(ds)
    szz = sc["contact_stress_zz"].reshape(X.shape)
    levels = np.unique(pts[:, 1])[2:-2]
    rows = [np.argmin(np.abs(zcol - z0)) for z0 in levels]
    ratio = szz[:, rows].mean(axis=0) / ob[:, rows].mean(axis=0)
    np.testing.assert_allclose(ratio, 1.0, atol=0.06)  # measured 0.97-1.02
    # and rho_p phi g depth with the measured packing fraction between level and top
    phi = sc["packing_fraction"].reshape(X.shape)
    top = float(np.max(frame.position[:, 2] + frame.radius))
    for j in rows:
        above = zcol >= zcol[j]
        phi_above = float(phi[:, above].mean(axis=0).sum() * 1e-4 / (top - zcol[j]))
        hydro = RHO_P * phi_above * G * (top - zcol[j])
        assert szz[:, j].mean() == pytest.approx(hydro, rel=0.08), zcol[j]
    # the lateral stress ratio K = s_xx / s_zz of a bed poured and settled (Jaky's
    # K0 = 1 - sin(phi_f) ~ 0.5 for a friction angle of ~30 deg); reported, loosely bound
    K = s["contact_stress_xx"].mean() / s["contact_stress_zz"].mean()
    assert 0.2 < K < 1.2


@pytest.mark.slow
def test_the_stress_keeps_its_plateau_as_the_kernel_shrinks(column):
    frame, W, T, _ = column
    # nodes inside every kernel's interior (the widest cutoff: lucy 1.5 mm, 5 mm)
    c, rmax = Kernel("lucy", 1.5e-3).cutoff, float(np.max(frame.radius))
    xs = np.linspace(c + rmax, W - c - rmax, 15)
    zs = np.array([0.0065, 0.0075])
    X, Z = np.meshgrid(xs, zs, indexing="ij")
    pts = np.column_stack([X.ravel(), Z.ravel()])
    means, scatter = [], []
    for w in (1.5e-3, 1e-3, 0.5e-3):
        s = point_sums(pts, frame, Kernel("lucy", w), T, RHO_P)["contact_stress_zz"]
        means.append(s.mean())
        scatter.append(s.std() / s.mean())
    # the mean stays (measured within 3 %) while the node-to-node scatter grows as the
    # kernel comes down to the grain scale
    np.testing.assert_allclose(means, means[0], rtol=0.08)
    assert scatter[0] < scatter[1] < scatter[2]


def test_shear_rate_and_the_mu_of_i_fit():
    x = np.linspace(0.0, 0.02, 21)
    z = np.linspace(0.0, 0.01, 11)
    X, Z = np.meshgrid(x, z, indexing="ij")
    # simple shear u = 50 z plus a rotation: gamma_dot = 50 /s; pure rotation gives 0
    np.testing.assert_allclose(shear_rate(50 * Z, 0 * Z, x, z), 50.0)
    np.testing.assert_allclose(shear_rate(-3 * Z, 3 * X, x, z), 0.0, atol=1e-12)
    rng = np.random.default_rng(3)
    I = 10 ** rng.uniform(-3, 0, 400)  # noqa: E741
    mu = mu_of_i(I, 0.38, 0.64, 0.28) + rng.normal(0, 0.01, I.size)
    pts = RheologyPoints(I, mu, np.ones_like(I), np.ones_like(I), np.ones_like(I),
                         np.zeros_like(I), "synthetic")
    fit = fit_mu_of_i(pts)
    assert fit.constrained
    assert fit.mu_s == pytest.approx(0.38, abs=0.01)
    assert fit.mu_2 == pytest.approx(0.64, abs=0.04)
    assert fit.I_0 == pytest.approx(0.28, rel=0.25)
    # a range far below I_0 does not pin mu_2 and I_0 down: said, not hidden
    low = I < 0.01
    part = RheologyPoints(I[low], mu[low], *(a[low] for a in (pts.pressure, pts.depth,
                                                             pts.x, pts.t)), "low")
    assert not fit_mu_of_i(part).constrained


def test_our_contact_list_is_lammps_for_the_same_state(tmp_path):
    """A bed of 160 equal spheres settled by our engine, handed to LAMMPS
    (gran/hooke/history with the same k_n and gamma_n: exact for equal masses) and
    evaluated there with no step: the same touching pairs and the same normal forces.
    LAMMPS starts the tangential springs from zero, so the tangential parts differ."""
    pytest.importorskip("lammps")
    from heapflow import bench
    from heapflow.backends.lammps_env import new_lammps
    from heapflow.dem import Material, Simulation, State, box_walls
    from heapflow.io.local_dump import iter_pair_local

    d, W, T = 2e-3, 0.016, 0.008
    a = d * 1.02
    g = np.arange(a / 2, W - a / 2 + 1e-9, a), np.arange(a / 2, T - a / 2 + 1e-9, a)
    pos = np.array([[x, y, a / 2 + a * k] for k in range(8) for y in g[1] for x in g[0]])
    pos += np.random.default_rng(1).uniform(-0.01, 0.01, pos.shape) * d
    st = State.from_arrays(pos, np.full(len(pos), d / 2), density=bench.DENSITY)
    mat = Material(collision_time=bench.T_C, restitution=bench.E, friction=bench.MU,
                   friction_wall=bench.MU, density=bench.DENSITY)
    box = np.array([W, T, 0.05])
    sim = Simulation(st, mat, box_walls([0, 0, 0], box), dt=bench.T_C / 40)
    sim.run(8000)
    ia, ib, f = sim.contact_forces()
    assert ia.size > 100
    s = sim.state
    order = np.argsort(s.ids)
    scene = bench.Scene(s.position[order], s.radius[order], s.velocity[order], box,
                        sim.dt, (0.0, 0.0, -9.81), s.angular_velocity[order])
    data = tmp_path / "bed.data"
    bench.write_lammps_data(scene, str(data))
    lmp = new_lammps()
    lmp.commands_list(bench.lammps_commands(str(data), scene))
    loc = tmp_path / "pairs.dump"
    lmp.commands_list(["compute pid all property/local patom1 patom2",
                       "compute pf all pair/local fx fy fz",
                       f"dump d all local 1 {loc} index c_pid[1] c_pid[2] c_pf[1] c_pf[2] "
                       "c_pf[3]", "run 0"])
    lmp.close()
    (lf,) = iter_pair_local(loc)
    rank = {int(i): k for k, i in enumerate(s.ids[order])}
    pa = scene.position[[rank[int(i)] for i in ia]]
    pb = scene.position[[rank[int(i)] for i in ib]]
    # a pair that separated within the step keeps its last sample's force in our list
    # (the engine's end-of-contact correction, docs/dem.md); LAMMPS lists touching pairs
    touching = np.linalg.norm(pa - pb, axis=1) < 2 * scene.radius[0]
    assert (~touching).sum() <= 3
    ia, ib, f, pa, pb = ia[touching], ib[touching], f[touching], pa[touching], pb[touching]
    # LAMMPS ids are our ranks in id order + 1 (the data file numbers atoms from 1)
    ours = [(rank[int(i)] + 1, rank[int(j)] + 1) for i, j in zip(ia, ib, strict=True)]
    assert list(zip(lf.ids_a.tolist(), lf.ids_b.tolist(), strict=True)) == sorted(ours)
    # normal components: ours along the branch vector against LAMMPS's normal force
    n = (pa - pb) / np.linalg.norm(pa - pb, axis=1)[:, None]
    fn_ours = np.einsum("ij,ij->i", f, n)
    fn_lammps = np.einsum("ij,ij->i", lf.force, n)  # the same pair order (asserted above)
    # measured: at most 2.2e-4 of the largest force, the dashpot's share: our step
    # formed it with the half-step velocities, LAMMPS's run 0 with the step's end ones
    scale = np.abs(fn_ours).max()
    assert np.abs(fn_ours - fn_lammps).max() < 2e-3 * scale


def test_lammps_deck_contacts_give_the_contact_stress(tmp_path, capsys):
    """The standalone deck with --contacts writes contacts.<step>.local at every dump;
    ``analyze --cg`` finds them beside the dumps, matches them by timestep and forms the
    contact stress: compression under gravity, carrying the heap's weight on its floor
    layer within the share the frictional side walls leave (0.5-1.1; measured 1.03: a heap
    1-2 cm high in a 6 mm gap hangs little of its weight on the walls)."""
    import re
    import subprocess
    from pathlib import Path

    pytest.importorskip("lammps")
    from heapflow.backends.lammps_deck import write_deck
    from heapflow.backends.lammps_env import lmp_executable
    from heapflow.cli import main
    from heapflow.io.netcdf import read_fields

    small = re.search(r'SMALL = """(.*?)"""', (Path(__file__).parent
                                               / "test_lammps_heap.py").read_text(), re.S)
    cfg = tmp_path / "small.toml"
    cfg.write_text(small.group(1))
    deck = write_deck(cfg, tmp_path / "deck", dump_every=0.02, contacts=True)
    assert "compute contact_forces all pair/local fx fy fz p1 p2 p3" in \
        (deck / "in.heap").read_text()
    res = subprocess.run([lmp_executable(), "-in", "in.heap", "-log", "none"], cwd=deck,
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0 and "heapflow: run complete" in res.stdout, res.stdout[-2000:]
    locs = sorted(deck.glob("contacts.*.local"))
    assert len(locs) == len(list(deck.glob("dump.*.lammpstrj"))) > 3
    nc = tmp_path / "cg.nc"
    capsys.readouterr()
    assert main(["analyze", str(deck), "-o", str(nc), "--quiet", "--cg", "gauss",
                 "--window", "0.02"]) == 0
    out = " ".join(capsys.readouterr().out.split())
    assert f"contact forces from {len(locs)} LAMMPS dump local file(s)" in out
    ds = read_fields(nc)
    assert "LAMMPS dump local" in ds.attrs["contact_stress"]
    szz = ds["contact_stress_zz"].values[-1]
    assert np.isfinite(szz).all() and np.nanmax(szz) > 0
    with np.errstate(invalid="ignore", divide="ignore"):
        share = ds["stress_zz"].values[-1] / overburden(ds)[-1]
    low = (ds["z"].values > 0.004) & (ds["z"].values < 0.006)
    inner = (ds["x"].values > 0.01) & (ds["x"].values < 0.03)
    mid = float(np.nanmedian(share[np.ix_(inner, low)]))
    assert 0.5 < mid < 1.1, mid
