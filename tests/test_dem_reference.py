"""The compiled engine against the plain numpy reference of one step
(:func:`heapflow.dem.reference.reference_step`).

A small jittered lattice of overlapping spheres in a box (some frozen, spinning, with a
sideways gravity and a moving bounded wall) is run for a few steps so that contacts carry
tangential history (particle-particle and particle-wall, some at the Coulomb limit, some
starting or ending); then one step of the engine (public API: ``Simulation.run(1)``) must
match one step of the reference.

Tolerance: 1e-12 of each quantity's largest magnitude. The reference sums a particle's
contact forces in another order (``np.add.at`` over pairs, then walls) than the engine
(canonical partner order), and evaluates some products in another association; each
operation is exact to 1.1e-16 relative, so the error on a sum is ~1e-16 of the largest
terms summed (forces on a particle nearly cancel in a packing, hence the scale of the
largest value, not a per-element relative tolerance). 1e-12 leaves a margin of ~1e4 for
the few dozen terms of a sum while any real difference (a missed contact, a wrong sign,
stale history) is many orders of magnitude larger.
"""

import numpy as np
import pytest

from heapflow.dem import Material, PlaneWall, Simulation, State, box_walls
from heapflow.dem.kernels import ContactParams, Particles, WallSet
from heapflow.dem.reference import reference_step

TOL = 1e-12


def make_sim() -> Simulation:
    rng = np.random.default_rng(14)
    spacing = 1.6e-3
    grid = np.stack(np.meshgrid(*(np.arange(5),) * 3, indexing="ij"), -1).reshape(-1, 3)
    pos = (grid + 0.5) * spacing + rng.uniform(-0.08, 0.08, grid.shape) * spacing
    rad = rng.uniform(0.49, 0.53, len(pos)) * spacing
    st = State.from_arrays(pos, rad, density=2500.0,
                           velocity=rng.normal(0.0, 0.05, pos.shape),
                           angular_velocity=rng.normal(0.0, 30.0, pos.shape))  # fmt: skip
    walls = box_walls([0, 0, 0], [5 * spacing] * 3)
    walls.append(PlaneWall([0, 0, 0.6e-3], [0.0, 0.2, 1.0], velocity=(0.0, 0.0, 0.02),
                           lo=[0, 0, -1], hi=[4e-3, 1, 1], friction=0.8, name="tilted"))
    mat = Material(friction=0.3, friction_wall=0.4)
    sim = Simulation(st, mat, walls, gravity=(2.0, 0.0, -9.81), skin=0.2e-3, sort_every=2)
    sim.freeze(np.arange(st.n) % 17 == 0)
    return sim


def reference_inputs(sim: Simulation):
    st = sim.state
    mat = sim.material
    t_c = mat.collision_time
    parts = Particles(st.n, st.position, st.velocity, st.angular_velocity, st.acceleration,
                      st.angular_acceleration, st.radius, st.mass, st.inertia, st.ids,
                      st.frozen)  # fmt: skip
    ck = sim.checkpoint_arrays()
    whist = ck["wall_history"]
    touching = whist[:, :, 3] > 0
    wmask = (touching * (np.int64(1) << np.arange(len(sim.walls)))).sum(axis=1)
    ws = sim.walls
    walls = WallSet(
        len(ws), whist, wmask, np.array([w.point for w in ws]),
        np.array([w.normal for w in ws]), np.array([w.velocity for w in ws]),
        np.array([w.lo for w in ws]), np.array([w.hi for w in ws]),
        np.array([mat.friction_wall if w.friction is None else w.friction for w in ws]),
        np.array([np.any(w.velocity != 0) for w in ws], dtype=np.uint8),
    )  # fmt: skip
    params = ContactParams(
        Material.stiffness_per_mass(t_c, mat.restitution),
        Material.damping_per_mass(t_c, mat.restitution),
        Material.stiffness_per_mass(t_c, mat.e_wall), Material.damping_per_mass(t_c, mat.e_wall),
        mat.stiffness_ratio, mat.tangential_damping, mat.friction,
    )  # fmt: skip
    return parts, history_of(ck), walls, params


def history_of(ck) -> dict:
    """{id_a * 2^32 + id_b: (4,) history} of a checkpoint's touching pairs."""
    pairs = zip(ck["contact_ids"], ck["contact_history"], strict=True)
    return {int((a << 32) | b): h for (a, b), h in pairs}


def close(new, ref, what):
    new = np.asarray(new, dtype=np.float64)
    ref = np.asarray(ref, dtype=np.float64)
    scale = float(np.abs(ref).max())
    assert scale > 0, what
    err = float(np.abs(new - ref).max())
    assert err <= TOL * scale, f"{what}: max error {err:.3g} = {err / scale:.3g} of {scale:.3g}"


@pytest.mark.parametrize("warm", [0, 12, 40])
def test_one_engine_step_matches_the_numpy_reference(warm):
    sim = make_sim()
    sim.run(warm)
    parts, history, walls, params = reference_inputs(sim)
    ref = reference_step(parts, history, walls, params, sim.dt, sim.gravity)
    ids0 = parts.ids.copy()
    sim.run(1)
    st = sim.state
    # rows may be re-sorted by a list rebuild: compare by id
    rows = np.argsort(st.ids)
    rrows = np.argsort(ids0)
    assert np.array_equal(st.ids[rows], ids0[rrows])
    for key, arr in (("pos", st.position), ("vel", st.velocity), ("omega", st.angular_velocity),
                     ("acc", st.acceleration), ("alpha", st.angular_acceleration)):
        close(arr[rows], ref[key][rrows], key)
    whist = sim.checkpoint_arrays()["wall_history"]
    close(whist[rows, :, :3], ref["whist"][rrows, :, :3], "wall tangential history")
    close(whist[rows, :, 3], ref["whist"][rrows, :, 3], "wall overlap")
    close([w.point for w in sim.walls], ref["wpoint"], "wall points")
    eng = history_of(sim.checkpoint_arrays())
    assert set(eng) == set(ref["history"])
    keys = sorted(eng)
    h_eng = np.array([eng[k] for k in keys])
    h_ref = np.array([ref["history"][k] for k in keys])
    close(h_eng[:, :3], h_ref[:, :3], "pair tangential history")
    close(h_eng[:, 3], h_ref[:, 3], "pair overlap")
    # the scene exercises what it should
    assert len(keys) > 100
    assert np.count_nonzero(np.abs(h_ref[:, :3]).sum(axis=1)) > (50 if warm else -1)
    assert np.count_nonzero(ref["whist"][:, :, 3] > 0) > 20
    assert st.frozen.sum() > 0
    if warm:
        assert set(history) != set(eng)  # contacts began or ended in this step
