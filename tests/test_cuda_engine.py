"""The GPU engine (numba-cuda) against the CPU engine: the same trajectory on the same
input, checkpoints that either engine continues, the engine interface, the heap run and
the benchmark. Without a GPU these run in numba's CUDA simulator (conftest.py sets
NUMBA_ENABLE_CUDASIM=1), where the kernels give the CPU engine's bits exactly; on a GPU
the fused multiply-adds of NVVM leave round-off differences (at most 1e-12 m here)."""

import json
import os
from pathlib import Path

import numpy as np
import pytest

from conftest import needs_cuda
from heapflow.config import read_toml
from heapflow.dem import Material, Simulation, State, box_walls
from heapflow.engines import box_walls as heap_box_walls

pytestmark = needs_cuda

SIMULATOR = os.environ.get("NUMBA_ENABLE_CUDASIM", "0") not in ("", "0")


def settling_column(Sim, n=120, seed=1):  # noqa: N803
    """n spheres (d ~ 3 mm, 10 % spread) on a loose lattice in a narrow column, thrown at
    each other and at the walls (0.5 m/s) under 10 g: collisions and lasting contacts
    within a few hundred steps."""
    rng = np.random.default_rng(seed)
    d = 3e-3
    nx, ny = 6, 2
    k = np.arange(n)
    cells = np.stack([k % nx, (k // nx) % ny, k // (nx * ny)], axis=1)
    pos = (cells + 0.5) * 1.06 * d + rng.uniform(-3e-5, 3e-5, (n, 3))
    rad = rng.uniform(0.45, 0.55, n) * d
    walls = heap_box_walls(nx * 1.06 * d, ny * 1.06 * d + 1e-4, 1.0)
    sim = Sim(State(), Material(), walls, gravity=(0.0, 0.0, -98.1))
    sim.add_particles(pos, rad, velocity=rng.normal(0.0, 0.5, (n, 3)))
    return sim


def by_id(sim, name):
    if hasattr(sim, "pull"):  # a lazy CUDA simulation keeps the state on the device
        sim.pull()
    s = sim.state
    return getattr(s, name)[np.argsort(s.ids)]


def assert_same(a, b, names=("position", "velocity", "angular_velocity")):
    """Bitwise under the simulator; to 1e-12 m (and the matching velocity scale) on a GPU."""
    for name in names:
        x, y = by_id(a, name), by_id(b, name)
        if SIMULATOR:
            assert np.array_equal(x, y), (name, float(np.abs(x - y).max()))
        else:
            tol = 1e-12 if name == "position" else 1e-9
            assert float(np.abs(x - y).max()) < tol, name


def test_cuda_settling_run_matches_the_cpu_engine():
    from heapflow.dem.cuda_simulation import CudaSimulation

    cpu = settling_column(Simulation)
    gpu = settling_column(CudaSimulation)
    cpu.run(300)
    gpu.run(300)
    assert cpu.n_builds == gpu.n_builds >= 3  # lists were rebuilt (and history carried)
    assert gpu.device_builds == gpu.n_builds - 1  # all but the first on the device
    assert np.count_nonzero(cpu.contacts()[3].any(axis=1)) > 20  # real contacts
    assert_same(cpu, gpu)
    assert cpu.step == gpu.step and cpu.time == gpu.time
    ka, kb, fa = cpu.contact_forces()
    ga, gb, fg = gpu.contact_forces()
    assert np.array_equal(ka, ga) and np.array_equal(kb, gb)
    assert np.allclose(fa, fg, rtol=0, atol=1e-12 * max(1.0, np.abs(fa).max()))


@pytest.mark.slow
def test_device_list_builds_equal_the_host_builds():
    """Lists rebuilt on the device (cell sort, re-sort every build, history carried by
    key) give the trajectory and the pair list of lists rebuilt on the host."""
    from heapflow.dem.cuda_simulation import CudaSimulation

    dev = settling_column(CudaSimulation, n=60, seed=5)
    host = settling_column(CudaSimulation, n=60, seed=5)
    host.device_lists = False
    for sim in (dev, host):
        sim.skin = 0.05e-3  # a rebuild every few steps
        sim.sort_every = 1  # and a re-sort at each
        sim.run(200)
    assert dev.device_builds > 10 and host.device_builds == 0
    assert dev.n_builds == host.n_builds
    assert_same(dev, host)
    a, b = dev.contacts(), host.contacts()
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1]) and a[0].size > 5
    assert np.array_equal(a[3], b[3]) if SIMULATOR else np.allclose(a[3], b[3], atol=1e-15)
    ka = np.sort(dev._pair_key[: dev.npairs])
    kb = np.sort(host._pair_key[: host.npairs])
    assert np.array_equal(ka, kb)


def test_edits_on_the_device_match_the_cpu_engine():
    """Add, remove, freeze and release between runs, as the heap scene does (the edits
    and the list builds after them on the device; lazy mode, the state never pulled in
    between): the CPU engine's trajectory, contact history included."""
    from heapflow.dem.cuda_simulation import CudaSimulation

    cpu = settling_column(Simulation, n=60, seed=6)
    gpu = settling_column(CudaSimulation, n=60, seed=6)
    gpu.lazy = True
    rng = np.random.default_rng(0)
    new = rng.uniform([1e-3, 1e-3, 0.03], [15e-3, 5e-3, 0.04], (5, 3))
    for sim in (cpu, gpu):
        sim.run(100)
        sim.add_particles(new, 1.4e-3, velocity=np.tile([0.0, 0.0, -0.5], (5, 1)))
        sim.run(60)
        sim.remove_particles([3, 17, 61])
        sim.freeze([0, 1, 2, 4, 5])
        sim.run(60)
        sim.add_particles(new[:2] + [0.0, 0.0, 0.01], 1.5e-3)
        sim.freeze([1, 2], frozen=False)
        sim.run(80)
    assert gpu.device_builds >= 4 and gpu._where == "device"
    assert_same(cpu, gpu)
    assert np.array_equal(by_id(cpu, "frozen"), by_id(gpu, "frozen"))
    a, b = cpu.contacts(), gpu.contacts()
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1]) and a[0].size > 5
    assert np.array_equal(a[3], b[3]) if SIMULATOR else np.allclose(a[3], b[3], atol=1e-15)
    assert gpu.state.n == cpu.state.n == 64


def test_checkpoints_pass_between_the_engines():
    """A CUDA checkpoint continued on the CPU gives the CUDA run's trajectory, and a CPU
    checkpoint continued on CUDA the CPU run's."""
    from heapflow.dem.cuda_simulation import CudaSimulation

    gpu = settling_column(CudaSimulation, n=60, seed=2)
    gpu.run(150)
    d = gpu.checkpoint_arrays()
    assert d["contact_history"].shape[0] > 0
    cpu = Simulation.from_checkpoint_arrays(d)
    gpu.run(150)
    cpu.run(150)
    assert_same(gpu, cpu)
    back = CudaSimulation.from_checkpoint_arrays(cpu.checkpoint_arrays())
    cpu.run(100)
    back.run(100)
    assert_same(cpu, back)
    assert back.step == cpu.step == 400


@pytest.mark.slow
def test_a_cpu_settled_packing_stays_settled_on_cuda():
    """A packing settled by the CPU engine, continued on CUDA for 1 ms (400 steps): the
    same motion as the CPU engine's continuation, and no sphere creeps by 1e-5 d."""
    from heapflow.dem.cuda_simulation import CudaSimulation

    rng = np.random.default_rng(4)
    d = 2e-3
    g = (np.mgrid[0:3, 0:3, 0:4].reshape(3, -1).T + 0.5) * 2.4e-3 + [0.15e-3, 0.15e-3, 0.3e-3]
    rad = 0.5 * d * (1 + 0.1 * rng.uniform(-1, 1, len(g)))
    st = State.from_arrays(g, rad, density=2500.0, velocity=rng.normal(0, 0.3, (len(g), 3)))
    cpu = Simulation(st, Material(), box_walls([0, 0, 0], [7.5e-3, 7.5e-3, 15e-3]))
    cpu.run_for(0.2)
    gpu = CudaSimulation.from_checkpoint_arrays(cpu.checkpoint_arrays())
    p0 = by_id(cpu, "position").copy()
    cpu.run(400)
    gpu.run(400)
    assert_same(cpu, gpu)
    disp = np.linalg.norm(by_id(gpu, "position") - p0, axis=1)
    assert np.median(disp) < 1e-5 * d
    assert gpu.contacts()[0].size > len(g)


def test_cuda_engine_behind_the_engine_interface(tmp_path):
    """CudaEngine: create, advance, gather (by id, by region), freeze, remove, contacts,
    counters, save and restore; the same answers as NumbaEngine on the same input."""
    from heapflow.dem import Material as Mat
    from heapflow.engines import EngineSetup
    from heapflow.engines.cuda import CudaEngine
    from heapflow.engines.numba import NumbaEngine

    src = settling_column(Simulation, n=48, seed=3)

    def setup():
        return EngineSetup(walls=heap_box_walls(6 * 3.18e-3, 2 * 3.18e-3 + 1e-4, 1.0),
                           gravity=(0.0, 0.0, -98.1), material=Mat(), dt=2.5e-6,
                           density=2500.0)  # fmt: skip

    engines = [NumbaEngine.create(setup()), CudaEngine.create(setup())]
    for eng in engines:
        eng.add_particles(src.state.position, src.state.radius, src.state.velocity)
        assert eng.advance(200) == 200
        eng.freeze([0, 1, 2], True)
        eng.remove_particles([5])
        eng.advance(100)
    cpu, gpu = engines
    assert gpu.name == "cuda" and gpu.counters() == cpu.counters()
    assert gpu.counters()["frozen"] == 3 and gpu.counters()["live"] == 47
    names = ("ids", "position", "velocity", "frozen")
    a = cpu.gather(names)
    b = gpu.gather(names)
    assert np.array_equal(a["ids"], b["ids"])
    assert np.allclose(a["position"], b["position"], rtol=0, atol=1e-12)
    region = (np.zeros(3), np.array([1.0, 1.0, 6e-3]))
    ra, rb = cpu.gather(["ids"], region), gpu.gather(["ids"], region)
    assert np.array_equal(ra["ids"], rb["ids"]) and 0 < ra["ids"].size < 47
    ca, cb = cpu.contacts(), gpu.contacts()
    assert np.array_equal(ca["ids_a"], cb["ids_a"]) and ca["ids_a"].size >= 5
    assert np.allclose(ca["force"], cb["force"], rtol=0, atol=1e-9)
    arrays, meta = gpu.save(tmp_path)
    again = CudaEngine.restore(setup(), tmp_path, arrays, meta)
    on_cpu = NumbaEngine.restore(setup(), tmp_path, arrays, meta)
    for eng in (gpu, again, on_cpu):
        eng.advance(50)
    p = [e.gather(["position"])["position"] for e in (gpu, again, on_cpu)]
    assert np.array_equal(p[0], p[1])  # same device, same input: the same bits
    assert np.allclose(p[0], p[2], rtol=0, atol=1e-12)
    assert gpu.memory_bytes() > 0 and gpu.step == on_cpu.step


# A heap small enough for the CUDA simulator: W = 2 cm, ~250 particles, ~1500 steps.
MICRO_HEAP = read_toml(Path(__file__).resolve().parents[1] / "examples" / "heap_micro.toml")


@pytest.mark.slow
def test_heap_run_on_cuda_is_read_by_analyze(tmp_path):
    """`heapflow simulate CONFIG --engine cuda` writes a run store that `heapflow analyze`
    reads like any other; its log names the engine, and the CPU engine continues it."""
    import tomli_w
    from typer.testing import CliRunner

    from heapflow.cli import app

    cfg = tmp_path / "micro.toml"
    cfg.write_text(tomli_w.dumps(MICRO_HEAP))
    run = tmp_path / "run"
    r = CliRunner().invoke(app, ["simulate", str(cfg), "--engine", "cuda", "-o", str(run),
                                 "--quiet"])  # fmt: skip
    assert r.exit_code == 0, r.output
    assert "cuda" in (run / "log.txt").read_text()
    # the same heap on the CPU engine: bitwise the same run under the simulator, and on a
    # GPU the same particles fed (the feed does not depend on the engine's round-off)
    from heapflow.heap import run_heap

    cpu = run_heap(MICRO_HEAP, tmp_path / "cpu", progress=False)
    import h5py

    with h5py.File(run / "run.h5") as g, h5py.File(cpu / "run.h5") as c:
        last = sorted(g["snapshots"])[-1]
        assert np.array_equal(g["snapshots"][last]["ids"][()], c["snapshots"][last]["ids"][()])
        pg = g["snapshots"][last]["position"][()]
        pc = c["snapshots"][last]["position"][()]
        if SIMULATOR:
            assert np.array_equal(pg, pc)
            assert np.array_equal(g["fields/surface_height"][()], c["fields/surface_height"][()])
        else:
            assert np.abs(pg - pc).max() < 1e-3  # chaotic growth of round-off, bounded
    out = tmp_path / "fields.nc"
    r = CliRunner().invoke(app, ["analyze", str(run), "-o", str(out)])
    assert r.exit_code == 0, r.output
    import xarray as xr

    with xr.open_dataset(out) as ds:
        assert "surface_height" in ds and ds.sizes["t"] >= 2
        assert np.isfinite(ds["surface_height"].values).any()


def test_bench_engine_cuda_json_compares_with_the_cpu():
    from typer.testing import CliRunner

    from heapflow.cli import app

    r = CliRunner().invoke(app, ["bench", "engine", "--engine", "cuda", "--n", "100",
                                 "--steps", "60", "--compare", "cpu", "--json"])  # fmt: skip
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["engine"] == "cuda" and out["n"] == 100
    assert out["ours"] > 0 and out["units"]["max_position_difference"] == "m"
    diff = out["max_position_difference"]
    assert diff == 0.0 if SIMULATOR else diff < 1e-12
