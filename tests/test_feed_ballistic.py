"""The collision-free (ballistic) feed stream (heapflow.heap.ballistic, feeder.ballistic).

Free flight is the engine's own arithmetic (bit for bit) and the closed form (to 1e-12 m);
a single dropped particle ends in the same bits with the stream on and off; the rules
that hand a particle to the engine (surface, wall, pair, engine particle); a whole tiny
heap run with the stream on is bitwise the run without it (fields, feed record,
snapshots, static bed), and so is a resume with particles in flight, or with the stream
switched off at the resume.
"""

import math

import h5py
import numpy as np
import pytest

from conftest import tiny_heap_config
from heapflow import dem
from heapflow.engines.base import box_walls
from heapflow.engines.numba import NumbaEngine
from heapflow.errors import ConfigError
from heapflow.heap import heap_config_from_dict, resolve_config, run_heap
from heapflow.heap.ballistic import BallisticStream, closed_form, free_flight
from heapflow.heap.feeding import LiveFeed
from heapflow.heap.scene import HeapScene
from heapflow.io.checkpoint import checkpoint_path, read_checkpoint
from heapflow.units import STANDARD_GRAVITY
from test_scene_pin import PINNED, pin_config, run_digest

G = np.array([0.0, 0.0, -STANDARD_GRAVITY])
R = 1e-3


def test_free_flight_is_the_engines_arithmetic_bit_for_bit_and_the_closed_form():
    dt, n = 2.5e-6, 40_000  # 0.1 s
    x0 = np.array([[0.011, 0.006, 0.25], [0.02, 0.003, 0.3]])
    v0 = np.array([[0.3, -0.05, -1.0], [0.0, 0.0, 0.0]])
    sim = dem.Simulation(dem.State(), dem.Material(), [], dt=dt, gravity=G)
    sim.add_particles(x0, np.full(2, R), velocity=v0)
    sim.run(n)
    pos, vel = x0.copy(), v0.copy()
    free_flight(pos, vel, n // 2, dt, G)  # in two pieces: the same operations
    free_flight(pos, vel, n - n // 2, dt, G)
    order = np.argsort(sim.state.ids)
    assert sim.state.position[order].tobytes() == pos.tobytes()
    assert sim.state.velocity[order].tobytes() == vel.tobytes()
    xc, vc = closed_form(x0, v0, n * dt, G)
    # round-off over 40 000 steps: 3e-13 m and 7e-12 m/s here
    assert np.abs(pos - xc).max() < 1e-12 and np.abs(vel - vc).max() < 1e-10


def drop_one(tmp_path, ballistic: bool, steps: int = 10_000):
    """One particle released in the feed zone of an empty tiny box (t_c = 4e-4 s, dt =
    1e-5 s) and followed for ``steps`` steps (0.1 s: it falls ~3 cm, lands and bounces),
    through the feed's insertion events. Returns (final state, handoffs, release)."""
    cfg = resolve_config(tiny_heap_config(preparation={"method": "fill"},
                                          feeder={"ballistic": ballistic}))
    feed = LiveFeed(cfg, np.random.Generator(np.random.PCG64(5)), cfg.geometry.height)
    rundir = tmp_path / f"drop{int(ballistic)}"
    rundir.mkdir()
    scene = HeapScene(cfg, rundir, NumbaEngine, feed)
    scene.start_new()
    fd = feed.inserter
    fd.schedule, fd.t_ref, fd.v_base = 0.0, 0.0, 4 / 3 * math.pi * fd.next_radius**3
    handed, released = [], []
    eng = scene.engine
    add = eng.add_particles

    def add_particles(position, radius, velocity=None, ids=None):
        handed.append((eng.step, np.array(position), np.array(velocity)))
        add(position, radius, velocity=velocity, ids=ids)

    eng.add_particles = add_particles
    if ballistic:
        rel = feed.stream.release
        feed.stream.release = lambda *a: (released.append((feed.stream.step, *a)),
                                          rel(*a))[-1]
    n = feed.n_insert
    for step in range(n, steps + 1, n):
        eng.advance(n)
        feed.insert(eng, step, eng.time)
    eng.advance(steps - eng.step)
    out = scene.gather(("ids", "position", "velocity", "angular_velocity"))
    scene.close()
    return out, handed, released


def test_a_single_dropped_particle_ends_in_the_same_bits_with_the_stream_on_and_off(
        tmp_path):
    on, handed_on, released = drop_one(tmp_path, True)
    off, handed_off, _ = drop_one(tmp_path, False)
    assert on["ids"].tolist() == off["ids"].tolist() == [0]
    for k in ("position", "velocity", "angular_velocity"):
        assert on[k].tobytes() == off[k].tobytes(), k  # bitwise, after its bounces
    assert off["velocity"][0, 2] != handed_off[0][2][0, 2]  # it did land meanwhile
    # in flight from release to 3 d above the floor, then the engine's: at its handoff it
    # is the closed-form fall from its release (to round-off)
    (s0, _, x0, v0, r), ((s1, x1, v1),) = released[0], handed_on
    assert s1 > s0 and x1[0, 2] - r[0] <= 3 * 0.002 + 0.002
    xc, vc = closed_form(x0, v0, (s1 - s0) * 1e-5, G)
    assert np.abs(x1 - xc).max() < 1e-12 and np.abs(v1 - vc).max() < 1e-12


def stream(gap=0.012, **kw) -> BallisticStream:
    st = BallisticStream(1e-5, G, box_walls(0.04, gap, 0.2), 0.006)
    st.observe_surface(np.arange(8) * 0.005 + 0.0025, np.full(8, kw.pop("surface", 0.02)))
    return st


def none_near():
    return {"position": np.zeros((0, 3)), "velocity": np.zeros((0, 3)),
            "radius": np.zeros(0)}


def test_a_particle_goes_before_a_wall_it_approaches_never_for_one_it_flies_along():
    st = stream(gap=0.03)
    y = 0.03 - R - 0.0055  # 5.5 mm from touching the front wall, 22 mm from the back
    st.release([10, 11, 12], [[0.005, y, 0.1], [0.015, y, 0.1], [0.025, y, 0.1]],
               [[0, 0, -1.0], [0, 0.5, -1.0], [0, -0.5, -1.0]], [R] * 3)
    due = st.due(1e-4, none_near(), 1e-3)
    assert due.tolist() == [False, True, False]  # along it; towards it; away from it
    assert st.reasons["wall"] == 1
    st.pop(due)
    assert st.ids.tolist() == [10, 12]


def test_the_heap_surface_calls_a_particle_within_the_handoff_distance():
    st = stream(surface=0.02)
    st.release([0, 1], [[0.01, 0.006, 0.02 + R + 0.0065], [0.03, 0.006, 0.02 + R + 0.0055]],
               [[0, 0, -1.0]] * 2, [R] * 2)
    assert st.due(1e-5, none_near(), 1e-4).tolist() == [False, True]
    assert st.due(1e-3, none_near(), 1e-4).tolist() == [True, True]  # 1 mm more fall


def test_two_in_flight_particles_on_a_collision_course_both_go_before_they_touch():
    st = stream()
    gap = 1e-4  # the upper one falls 2 m/s faster: touches after 5e-5 s
    st.release([0, 1, 2], [[0.01, 0.006, 0.1], [0.01, 0.006, 0.1 + 2 * R + gap],
                           [0.03, 0.006, 0.1]],
               [[0, 0, -1.0], [0, 0, -3.0], [0, 0, -1.0]], [R] * 3)
    assert not st.due(4e-5, none_near(), 1e-4).any()
    assert st.due(6e-5, none_near(), 1e-4).tolist() == [True, True, False]
    assert st.reasons["pair"] == 2


def test_an_engine_particle_in_free_flight_counts_by_touching_one_in_contact_by_its_turn():
    st = stream()
    st.release([5], [[0.01, 0.006, 0.1]], [[0, 0, -1.0]], [R])
    below = [0.01, 0.006, 0.1 - 2 * R - 5e-4]  # 0.5 mm below, falling alike
    alone = {"position": np.array([below]), "velocity": np.array([[0, 0, -1.0]]),
             "radius": np.array([R])}
    assert not st.due(1e-4, alone, 1e-3).any()
    # the same particle about to be hit from the side at 2 m/s: it may be turned by up to
    # 2 * 2 m/s * 1e-4 s = 0.4 mm, and the one in flight must keep that away
    hit = {"position": np.array([below, [below[0] + 2 * R + 1e-5, 0.006, below[2]]]),
           "velocity": np.array([[0, 0, -1.0], [-2.0, 0, -1.0]]),
           "radius": np.array([R, R])}
    assert not st.due(1e-4, hit, 1e-3).any()
    near = dict(hit, position=hit["position"] + [0, 0, 2e-4])  # 0.3 mm below now
    assert st.due(1e-4, near, 1e-3).tolist() == [True]
    assert st.reasons["particle"] == 1


def test_the_stream_state_round_trips():
    st = stream()
    st.release([3, 4], [[0.01, 0.006, 0.1], [0.02, 0.004, 0.11]], [[0, 0, -1.0]] * 2,
               [R, 0.9 * R])
    st.advance_to(17)
    again = stream()
    again.load(st.state(), st.arrays())
    for k in ("ids", "position", "velocity", "radius"):
        assert getattr(again, k).tobytes() == getattr(st, k).tobytes()
    assert again.step == 17 and again.surface[1].tolist() == st.surface[1].tolist()


def test_the_option_is_validated_like_the_other_keys():
    cfg = resolve_config(tiny_heap_config())
    assert isinstance(cfg.feeder.ballistic, bool)
    assert cfg.handoff_distance == pytest.approx(3 * cfg.particles.diameter)
    got = heap_config_from_dict(tiny_heap_config(feeder={"handoff_distance": "5 mm"}))
    assert got.handoff_distance == pytest.approx(0.005)
    for bad, key in (({"ballistic": "sometimes"}, "feeder.ballistic"),
                     ({"handoff_distance": -1.0}, "feeder.handoff_distance")):
        with pytest.raises(ConfigError, match=key):
            heap_config_from_dict(tiny_heap_config(feeder=bad))


def h5_datasets(path) -> dict:
    out = {}
    with h5py.File(path) as f:
        f.visititems(lambda name, obj: out.__setitem__(name, obj[()])
                     if isinstance(obj, h5py.Dataset) else None)
    return out


def test_a_tiny_heap_run_is_bitwise_the_same_with_the_stream_on_and_off(tmp_path):
    runs = {}
    for b in (True, False):
        runs[b] = tmp_path / f"b{int(b)}"
        run_heap(tiny_heap_config(feeder={"ballistic": b}), runs[b], progress=False)
    a, b = h5_datasets(runs[True] / "run.h5"), h5_datasets(runs[False] / "run.h5")
    assert sorted(a) == sorted(b)  # every snapshot, field, feed row and static record
    for k in a:
        assert np.asarray(a[k]).tobytes() == np.asarray(b[k]).tobytes(), k
    with h5py.File(runs[True] / "run.h5") as f:
        s = dict(f.attrs)
        last = f["snapshots"][sorted(f["snapshots"])[-1]]
        snap_ids = set(last["ids"][()].tolist())
    assert s["ballistic_mean_in_flight"] > 20 and s["ballistic_handed"] > 100
    assert s["ballistic_in_flight"] > 0 and s["ballistic_handoff_surface"] > 0
    # the last snapshot holds the particles still in flight, with their ids
    heap = read_checkpoint(checkpoint_path(runs[True]))[1]
    assert heap["stream_ids"].size == s["ballistic_in_flight"]
    assert set(heap["stream_ids"].tolist()) <= snap_ids
    log = (runs[True] / "log.txt").read_text()
    assert "ballistic feed stream:" in log and "more in flight" in log


@pytest.mark.parametrize("second", [True, False])
def test_a_resume_with_particles_in_flight_is_bitwise(tmp_path, second):
    """The pin's run (0.01 s, then extended to 0.03 s) with the stream on, resumed with
    it on or off, is the pinned run (recorded without the stream), bit for bit."""
    def cfg(duration, ballistic):
        c = pin_config(duration)
        c["feeder"]["ballistic"] = ballistic
        return c

    out = tmp_path / "run"
    run_heap(cfg(0.01, True), out, progress=False)
    heap, meta = read_checkpoint(checkpoint_path(out))[1:]
    assert heap["stream_ids"].size > 0  # particles in flight in the checkpoint
    run_heap(cfg(0.03, second), out, progress=False, resume=True)
    assert run_digest(out) == PINNED


def test_a_checkpoint_from_before_the_stream_resumes_with_it_off(tmp_path):
    """A checkpoint written before the stream existed (no record of the engine's first
    ids) continues with feeder.ballistic off, says so, and gives the pinned run."""
    import json

    out = tmp_path / "run"
    c = pin_config(0.01)
    c["feeder"]["ballistic"] = False
    run_heap(c, out, progress=False)
    path = checkpoint_path(out)
    with h5py.File(path, "r+") as f:
        meta = json.loads(f.attrs["meta"])
        del meta["n_initial"]
        f.attrs["meta"] = json.dumps(meta)
        del f.attrs["sha256"]  # checkpoints of that time carried no checksum either
    c = pin_config(0.03)
    c["feeder"]["ballistic"] = True
    run_heap(c, out, progress=False, resume=True)
    assert "predates the ballistic feed stream" in (out / "log.txt").read_text()
    assert run_digest(out) == PINNED


def heap_summary(rundir) -> dict:
    """The feed record, the final count, the surface and its mean slope of a run."""
    from heapflow.analysis.surface import mean_slope
    from heapflow.io.runstore import open_run

    with open_run(rundir) as run:
        f = run.read_fields()
    with h5py.File(rundir / "run.h5") as g:
        feed = {k: g[f"feed/{k}"][()] for k in g["feed"]}
        last = g["snapshots"][sorted(g["snapshots"])[-1]]
        n = last["ids"].shape[0] + g["static/ids"].shape[0]
    return {"feed": feed, "count": n, "h": f.surface_height, "u": f.velocity_x,
            "phi": f.packing_fraction,
            "slope": float(mean_slope(f.surface_height[-1], f.x_surface, x_min=0.015))}


@pytest.mark.slow
def test_seeds_on_and_off_give_the_same_feed_record_heap_and_fields(tmp_path):
    """Three seeds of the tiny heap with the stream on and off: the feed record, the
    final particle count, the surface and its mean slope are the same bits for each
    seed, while they differ from seed to seed (the comparison is not empty)."""
    res = {}
    for seed in (1, 2, 3):
        for b in (True, False):
            out = tmp_path / f"{seed}_{int(b)}"
            run_heap(tiny_heap_config(run={"seed": seed}, feeder={"ballistic": b}), out,
                     progress=False)
            res[seed, b] = heap_summary(out)
    for seed in (1, 2, 3):
        on, off = res[seed, True], res[seed, False]
        assert on["count"] == off["count"] and on["slope"] == off["slope"]
        for k in ("h", "u", "phi"):
            assert on[k].tobytes() == off[k].tobytes(), k
        for k in off["feed"]:
            assert on["feed"][k].tobytes() == off["feed"][k].tobytes(), k
    slopes = [res[s, False]["slope"] for s in (1, 2, 3)]
    assert np.ptp(slopes) > 0 and len({res[s, False]["count"] for s in (1, 2, 3)}) > 1
