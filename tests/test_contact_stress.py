"""Contact stress from the engine's contact forces (coarse-grained, Weinhart et al. 2012):
it carries a settled column's weight, and a heap run's snapshots hold the forces."""

import os

import numpy as np
import pytest

from conftest import tiny_heap_config
from heapflow.analysis.cg import Kernel, Particles, analyze_run_cg, point_sums
from heapflow.dem import Material, Simulation, State, box_walls
from heapflow.heap import run_heap


def translational_energy(st) -> float:
    """0.5 sum m v^2 (J): the spins are left out (below)."""
    v = st.velocity
    return float(0.5 * np.sum(st.mass * (v * v).sum(axis=1)))


def settled_column(seed: int = 2):
    """180 spheres settled in a 2 cm x 6 mm box with frictionless walls (e = 0.1, mu =
    0.4 between spheres): nothing but the contacts below a level carries the weight above
    it. Settled by a criterion, the translational energy below 1e-10 J (over the seeds 1-8
    reached after 90 000-105 000 steps), not after a fixed number of steps: a chaotic
    settling comes to rest at another moment for every valid trajectory. The spins are
    not part of it: without rolling or twisting resistance a sphere may go on spinning
    about its contact normal at up to ~60 rad/s (1e-9 J) in a column at rest."""
    rng = np.random.default_rng(seed)
    W, T, d = 0.02, 0.006, 2e-3
    a = 1.05 * d
    xs = np.arange(a / 2, W - a / 2 + 1e-9, a)
    ys = np.arange(a / 2, T - a / 2 + 1e-9, a)
    zs = a / 2 + a * np.arange(10)
    pos = np.array([[x, y, z] for z in zs for y in ys for x in xs])
    pos += rng.uniform(-0.02, 0.02, pos.shape) * d
    st = State.from_arrays(pos, 0.5 * d * rng.uniform(0.9, 1.0, len(pos)), density=2500.0)
    sim = Simulation(st, Material(restitution=0.1, friction=0.4, friction_wall=0.0),
                     box_walls([0, 0, 0], [W, T, 0.1]))
    sim.run(60_000)
    while translational_energy(sim.state) > 1e-10 and sim.step < 240_000:
        sim.run(15_000)
    return sim, W, T


@pytest.mark.slow
def test_contact_stress_carries_the_weight_of_a_settled_column():
    # HEAPFLOW_TEST_SEED=N runs it on another packing (the margins were set over 1-8)
    sim, W, T = settled_column(int(os.environ.get("HEAPFLOW_TEST_SEED", 2)))
    st = sim.state
    assert translational_energy(st) < 1e-10  # settled
    ia, ib, f = sim.contact_forces()
    assert ia.size > 150 and np.all(ia < ib)
    frame = Particles(0.0, st.position, st.velocity, st.radius, ids=st.ids,
                      contacts={"ids_a": ia, "ids_b": ib, "force": f})
    kernel = Kernel("gauss", 1.0e-3)
    dx = 2e-4
    # x force of the end walls x = 0 and x = W on each sphere (k_w delta; at rest, no
    # damping force)
    kw = Material.stiffness_per_mass(1e-4, 0.1)
    x, r = st.position[:, 0], st.radius
    wall_push = st.mass * kw * (np.maximum(r - x, 0) - np.maximum(x + r - W, 0))
    xg = np.arange(-kernel.cutoff, W + kernel.cutoff, dx) + dx / 2
    for z0 in (0.004, 0.007):
        s = point_sums(np.column_stack([xg, np.full_like(xg, z0)]), frame, kernel, T, 2500.0)
        load = float(np.sum(s["contact_stress_zz"]) * dx * T)  # N, compression positive
        # the weight above z0 (a sphere cut by the level counted by its height share)
        share = np.clip((st.position[:, 2] + st.radius - z0) / (2 * st.radius), 0.0, 1.0)
        weight = float(np.sum(st.mass * 9.81 * share))
        assert load == pytest.approx(weight, rel=0.03), z0
        # the net shear load on a level balances the end walls' (frictionless: normal)
        # pushes on the part above it; a jammed column's two end walls need not push
        # equally (seeds 1-6: shear up to 13 % of the weight, the balance to 1.4 %)
        shear = float(np.sum(s["contact_stress_xz"]) * dx * T)
        assert abs(shear + float(np.sum(wall_push * share))) < 0.03 * weight, z0


def test_heap_snapshots_hold_contact_forces_and_cg_forms_the_contact_stress(tmp_path):
    out = tmp_path / "run"
    skip = {"freeze_depth": 0.008, "remove_depth": 0.016, "interval": 0.005, "rest_speed": 0.01}
    cfg = tiny_heap_config(static_bed=skip, run={"duration": 0.02, "threads": 1},
                           preparation={"duration": 0.04, "steady_window": 0.02})
    run_heap(cfg, out, progress=False)
    import h5py

    with h5py.File(out / "run.h5") as fh:
        last = fh["snapshots"][sorted(fh["snapshots"])[-1]]
        c = last["contacts"]
        assert c["ids_a"].shape[0] > 100 and c["force"].shape == (c["ids_a"].shape[0], 3)
        assert np.all(c["ids_a"][()] < c["ids_b"][()])
    ds = analyze_run_cg(out, "gauss", window=None)
    assert "computed from the snapshots' contact forces" in ds.attrs["contact_stress"]
    szz = ds["contact_stress_zz"].values
    assert ds["contact_stress_zz"].attrs["units"] == "Pa"
    assert np.isfinite(szz).any()
    assert np.nanmax(szz) > 0.0  # compression positive under gravity
    assert np.isnan(szz).any()  # the frozen bed's own contacts are not evaluated
