"""Engine benchmark: a dense granular column collapsing in a quasi-2D box, run with this
engine and with LAMMPS (``pair_style gran/hooke/history``, ``fix wall/gran``) on the
same particles, parameters and time step.

Used by ``heapflow bench engine`` (:func:`compare`) and ``benchmarks/bench_engine.py``;
not part of the engine (:mod:`heapflow.dem`).

Scene: box W x T x H with T = 12 mm (the gap), spheres d = 2 mm +-10% (uniform) at
2500 kg/m^3 on an FCC lattice (spacing 1.11 d_mean, no overlaps) filling the left half of
the box to a column twice as high as the final bed, small random velocities, gravity
-z; the paper's contact parameters (t_c = 1e-4 s, e = 0.8, mu = mu_w = 0.4,
k_t = 2/7 k_n), dt = t_c/40. Released at t = 0, the column slumps into a dense flow.

LAMMPS's Hookean styles take an absolute k_n (force/distance) but a damping per unit
effective mass (gamma_n in 1/time, multiplied by m_eff inside). We pass
gamma_n = -2 ln(e)/t_c, identical to ours, and k_n = m_ref (pi^2 + ln^2 e)/t_c^2 with
m_ref the effective mass of two mean spheres, so t_c and e are exact for mean pairs and
deviate slightly (sqrt of the mass ratio) for others; for walls LAMMPS uses m_eff = m_i
with the same absolute k_n, so its wall contacts last sqrt(2) longer. Same operation
count per contact, which is what the timing compares.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass

import numpy as np

from .dem.material import default_timestep
from .errors import HeapflowError

GAP = 0.012
D_MEAN = 2e-3
DENSITY = 2500.0
T_C = 1e-4
E = 0.8
MU = 0.4
TILT = 30.0  # degrees: gravity's angle from -z during the timed runs


@dataclass
class Scene:
    position: np.ndarray
    radius: np.ndarray
    velocity: np.ndarray
    box: np.ndarray  # (3,) W, T, H
    dt: float
    gravity: tuple = (0.0, 0.0, -9.81)
    angular_velocity: np.ndarray | None = None

    @property
    def n(self) -> int:
        return len(self.radius)


def make_scene(n: int, seed: int = 1, prep_steps: int = 6000, prep_class=None) -> Scene:
    """``n`` spheres in a dense bed (see the module docstring), prepared by ``prep_steps``
    untimed steps of this engine so that the timed runs start from a dense, flowing bed
    with enduring contacts (the tangential history starts from zero in both codes)."""
    if n < 10:
        raise HeapflowError(f"bench: n must be >= 10, got {n}")
    rng = np.random.default_rng(seed)
    rmax = 1.1 * D_MEAN / 2
    a = 2 * rmax * 1.005  # nearest-neighbour spacing: no overlap even for d_max
    v = math.pi / 6 * D_MEAN**3
    # FCC lattice, solid fraction 0.74 (d_mean/a)^3 ~ 0.55; bed height ~ W/3
    phi = 0.74 * (D_MEAN / a) ** 3
    area = n * v / (phi * GAP)
    width = math.sqrt(area * 3.0)
    c = a * math.sqrt(2.0)
    basis = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]]) * c
    lo = np.full(3, rmax * 1.01)
    hi = np.array([width, GAP, 10 * width]) - lo
    nx = int((hi[0] - lo[0]) / c) + 2
    ny = int((hi[1] - lo[1]) / c) + 2
    nz = int(4 * width / c) + 2
    g = np.mgrid[0:nx, 0:ny, 0:nz].reshape(3, -1).T * c
    pts = (g[:, None, :] + basis[None, :, :]).reshape(-1, 3) + lo
    pts = pts[np.all((pts >= lo) & (pts <= hi), axis=1)]
    pts = pts[np.lexsort((pts[:, 0], pts[:, 1], pts[:, 2]))]
    if len(pts) < n:
        raise HeapflowError(f"bench: the lattice holds only {len(pts)} < {n} spheres")
    pts = pts[:n]
    radius = 0.5 * D_MEAN * (1 + 0.1 * rng.uniform(-1, 1, n))
    vel = rng.normal(0.0, 0.05, (n, 3))
    box = np.array([width, GAP, pts[:, 2].max() + 2 * rmax])
    # gravity 30 degrees off vertical, towards +x: the bed avalanches against the endwall
    th = math.radians(TILT)
    gravity = (9.81 * math.sin(th), 0.0, -9.81 * math.cos(th))
    scene = Scene(pts, radius, vel, box, default_timestep(T_C), gravity)
    if prep_steps > 0:
        _prepare(scene, prep_steps, prep_class)
    return scene


def _prepare(scene: Scene, steps: int, cls=None) -> None:
    """Compact the lattice into a dense bed: heavily damped contacts (e = 0.1) under 20 g
    (vertical) for half the steps, then gravity ramped down to 1 g. Results are cached
    (``$XDG_CACHE_HOME/heapflow``) because they take a while for large n."""
    from .dem import Material
    from .io.atomic import atomic_path

    cache = os.path.join(
        os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache")), "heapflow"
    )
    digest = hashlib.sha1(scene.radius.tobytes() + scene.position.tobytes()).hexdigest()[:12]
    engine = "" if cls is None else "-" + cls.__name__  # the GPU's bed differs in round-off
    key = f"bench-scene-v1-{scene.n}-{steps}-{digest}{engine}"
    path = os.path.join(cache, key + ".npz")
    if os.path.exists(path):
        try:
            z = np.load(path)
            scene.position = z["position"]
            scene.velocity = z["velocity"]
            scene.angular_velocity = z["angular_velocity"]
            return
        except (OSError, KeyError, ValueError):
            pass
    sim = _our_sim(scene, cls)
    sim.material = Material(collision_time=T_C, restitution=0.1, friction=MU,
                            friction_wall=MU, density=DENSITY)  # fmt: skip
    half = steps // 2
    sim.gravity = np.array([0.0, 0.0, -20 * 9.81])
    sim.run(half)
    ramp = 10
    for i in range(ramp):
        f = (i + 1) / ramp
        sim.gravity = np.array([0.0, 0.0, -9.81 * (20 * (1 - f) + f)])
        sim.run((steps - half) // ramp)
    order = np.argsort(sim.state.ids)
    scene.position = sim.state.position[order].copy()
    scene.velocity = sim.state.velocity[order].copy()
    scene.angular_velocity = sim.state.angular_velocity[order].copy()
    try:
        with atomic_path(path, suffix=".npz") as tmp:
            np.savez(tmp, position=scene.position, velocity=scene.velocity,
                     angular_velocity=scene.angular_velocity)  # fmt: skip
    except OSError:
        pass


def _our_sim(scene: Scene, cls=None):
    """The scene as a :class:`~heapflow.dem.Simulation` (or ``cls``, e.g. the CUDA one)."""
    from .dem import Material, Simulation, State, box_walls

    cls = Simulation if cls is None else cls

    st = State.from_arrays(scene.position, scene.radius, density=DENSITY,
                           velocity=scene.velocity,
                           angular_velocity=scene.angular_velocity)  # fmt: skip
    walls = [w for w in box_walls([0, 0, 0], scene.box) if w.name != "z+"]
    mat = Material(collision_time=T_C, restitution=E, friction=MU, friction_wall=MU,
                   density=DENSITY)  # fmt: skip
    return cls(st, mat, walls, dt=scene.dt, gravity=scene.gravity)


def state_digest(state) -> str:
    """First 16 hex digits of the SHA-256 of ids, positions, velocities and spins (in id
    order): the same on every x86-64 processor, thread count and restart for the same run
    (docs/dem.md, "Reproducibility")."""
    order = np.argsort(state.ids, kind="stable")
    h = hashlib.sha256()
    for a in (state.ids, state.position, state.velocity, state.angular_velocity):
        h.update(np.ascontiguousarray(np.asarray(a)[order]).tobytes())
    return h.hexdigest()[:16]


def _mem_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def run_ours(scene: Scene, steps: int, threads: int, warmup: int = 50) -> dict:
    """Time this engine; returns particle-steps/s, compile and memory figures."""
    from .dem import set_threads

    set_threads(threads)
    t0 = time.perf_counter()
    sim = _our_sim(scene)
    sim.run(warmup)
    # a list build with contacts compiles the history kernels (the warm-up's first build
    # has none): with a cold numba cache their compilation would land in the timed run
    sim.rebuild()
    t_first = time.perf_counter() - t0
    t1 = time.perf_counter()
    sim.run(steps)
    el = time.perf_counter() - t1
    ke = sim.state.kinetic_energy()
    return {
        "code": "heapflow",
        "state_digest": state_digest(sim.state),
        "workers": threads,
        "n": scene.n,
        "steps": steps,
        "seconds": el,
        "particle_steps_per_s": scene.n * steps / el,
        "startup_s": t_first,
        "peak_rss_mb": _mem_mb(),
        "bytes_per_particle": sim.memory_bytes() / scene.n,
        "kinetic_energy": ke,
        "pairs": sim.npairs,
        "builds": sim.n_builds,
    }


#: Our phases, in the order of LAMMPS's timing table where they match.
PHASES = ("pair", "gather", "walls", "integrate", "neighbour", "other")


def phase_breakdown(scene: Scene, steps: int, threads: int, warmup: int = 50) -> dict:
    """Where our engine's time goes: ``steps`` steps of the scene run kernel by kernel (the
    same kernels in the same order as :func:`heapflow.dem.kernels.advance_block`, so the
    same trajectory) with a clock around each. Seconds per phase: ``pair`` (forces of the
    listed pairs into the contact buffer), ``gather`` (each particle's sum of its contacts
    and the second half kick), ``walls`` (particle-wall contacts, inside the gather kernel:
    measured apart on a copy of the state as the gather with minus without walls),
    ``integrate`` (first half kick and drift), ``neighbour`` (cell and Verlet list
    rebuilds, re-sorting, history carrying) and ``other`` (the rest of the wall time);
    plus ``total`` and ``builds``."""
    from .dem import set_threads

    set_threads(threads)
    sim = _our_sim(scene)
    sim.run(warmup)
    return profiled_steps(sim, steps)


def profiled_steps(sim, steps: int) -> dict:
    """:func:`phase_breakdown`'s clocked steps on a given simulation (static walls, no
    operations): the same trajectory as ``sim.run(steps)``."""
    from .dem import kernels as K

    t = dict.fromkeys(PHASES, 0.0)
    clock = time.perf_counter
    dt = sim.dt
    gx, gy, gz = (float(v) for v in sim.gravity)
    nw, wp, wn, wv, wlo, whi, wmu = sim._wall_arrays()
    moving = np.zeros(max(nw, 1), dtype=np.uint8)
    walls = K.WallSet(int(nw), sim._whist, sim._wmask, wp, wn, wv, wlo, whi, wmu, moving)
    cp = sim._contact_params()
    half2 = (0.5 * sim._skin()) ** 2
    builds0 = sim.n_builds
    t_start = clock()
    for _ in range(steps):
        t0 = clock()
        K.kick_drift(dt, sim._particles(), sim._pair_list())
        t1 = clock()
        t["integrate"] += t1 - t0
        if K.max_value(sim._disp2, sim.state.n) > half2:
            sim.rebuild()
            t["neighbour"] += clock() - t1
        t0 = clock()
        parts, plist = sim._particles(), sim._pair_list()
        K.pair_forces(dt, parts, plist, cp)
        t1 = clock()
        K.gather_kick_drift(dt, gx, gy, gz, parts, plist, walls, cp, False)
        t2 = clock()
        t["pair"] += t1 - t0
        t["gather"] += t2 - t1
    total = clock() - t_start
    # walls: the gather with and without them, on a copy of the state
    parts = K.Particles(*(np.copy(v) if isinstance(v, np.ndarray) else v
                          for v in sim._particles()))  # fmt: skip
    plist = sim._pair_list()
    no_walls = walls._replace(nwalls=0, whist=walls.whist.copy(), wmask=walls.wmask.copy())
    with_walls = walls._replace(whist=walls.whist.copy(), wmask=walls.wmask.copy())
    reps = max(5, min(50, steps))
    cost = {}
    for name, ws in (("with", with_walls), ("without", no_walls)):
        K.gather_kick_drift(dt, gx, gy, gz, parts, plist, ws, cp, False)
        best = float("inf")
        for _ in range(3):
            t0 = clock()
            for _ in range(reps):
                K.gather_kick_drift(dt, gx, gy, gz, parts, plist, ws, cp, False)
            best = min(best, (clock() - t0) / reps)
        cost[name] = best
    share = max(0.0, cost["with"] - cost["without"]) / cost["with"] if cost["with"] > 0 else 0.0
    t["walls"] = t["gather"] * share
    t["gather"] -= t["walls"]
    t["other"] = max(0.0, total - sum(t[k] for k in PHASES if k != "other"))
    t["total"] = total
    t["builds"] = sim.n_builds - builds0
    return t


#: LAMMPS's timing table sections, and the phase of ours each one is compared with.
LAMMPS_SECTIONS = {
    "Pair": "pair",
    "Neigh": "neighbour",
    "Comm": "other",
    "Output": "other",
    "Modify": "walls + integrate",
    "Other": "other",
}


def lammps_breakdown(log_text: str) -> dict:
    """Seconds per section (average over ranks) of the last timing table in a LAMMPS
    log ("Pair", "Neigh", "Comm", "Output", "Modify", "Other"); {} if there is none."""
    out: dict = {}
    lines = log_text.splitlines()
    start = None
    for i, line in enumerate(lines):
        if line.startswith("Section |"):
            start = i
    if start is None:
        return out
    for line in lines[start + 2 :]:
        cells = [c.strip() for c in line.split("|")]
        if len(cells) < 3 or cells[0] not in LAMMPS_SECTIONS:
            if out:
                break
            continue
        try:
            out[cells[0]] = float(cells[2])
        except ValueError:
            continue
    return out


# ---------------------------------------------------------------------------------------
# LAMMPS


def _load_mpi() -> None:
    """The PyPI LAMMPS wheel links libmpi from the environment's lib/: load it first."""
    import ctypes

    for d in (os.path.join(sys.prefix, "lib"), os.path.join(sys.base_prefix, "lib")):
        p = os.path.join(d, "libmpi.so.12")
        if os.path.exists(p):
            ctypes.CDLL(p, mode=ctypes.RTLD_GLOBAL)
            return


def lammps_parameters() -> dict:
    """kn, kt (N/m), gamma_n, gamma_t (1/s) for LAMMPS gran/hooke/history (see module
    docstring)."""
    m = DENSITY * math.pi / 6 * D_MEAN**3
    m_ref = m / 2
    le = math.log(E)
    kn = m_ref * (math.pi**2 + le**2) / T_C**2
    return {"kn": kn, "kt": 2.0 / 7.0 * kn, "gamma_n": -2.0 * le / T_C, "gamma_t": 0.0}


def write_lammps_data(scene: Scene, path: str) -> None:
    """A LAMMPS data file (atom_style sphere) with the scene's particles."""
    w, t, h = (float(v) for v in scene.box)
    lines = [
        "heapflow bench scene",
        "",
        f"{scene.n} atoms",
        "1 atom types",
        "",
        f"0 {w!r} xlo xhi",
        f"0 {t!r} ylo yhi",
        f"0 {h!r} zlo zhi",
        "",
        "Atoms # sphere",
        "",
    ]
    pos = scene.position.tolist()
    dia = (2 * scene.radius).tolist()
    for i in range(scene.n):
        x, y, z = pos[i]
        lines.append(f"{i + 1} 1 {dia[i]!r} {DENSITY!r} {x!r} {y!r} {z!r}")
    lines += ["", "Velocities", ""]
    vel = scene.velocity.tolist()
    om = (np.zeros((scene.n, 3)) if scene.angular_velocity is None
          else scene.angular_velocity).tolist()  # fmt: skip
    for i in range(scene.n):
        vx, vy, vz = vel[i]
        wx, wy, wz = om[i]
        lines.append(f"{i + 1} {vx!r} {vy!r} {vz!r} {wx!r} {wy!r} {wz!r}")
    with open(path, "w") as f:
        f.write("\n".join(lines) + "\n")


def lammps_commands(data_path: str, scene: Scene) -> list[str]:
    p = lammps_parameters()
    skin = 0.4 * float(scene.radius.max())
    w, t, h = (float(v) for v in scene.box)
    gran = f"hooke/history {p['kn']!r} {p['kt']!r} {p['gamma_n']!r} {p['gamma_t']!r} {MU} 0"
    g = [float(v) for v in scene.gravity]
    gmag = float(np.linalg.norm(g))
    return [
        "units si",
        "atom_style sphere",
        "atom_modify map array",
        "boundary f f f",
        "newton off",
        "comm_modify vel yes",
        f"read_data {data_path}",
        f"pair_style gran/{gran}",
        "pair_coeff * *",
        f"neighbor {skin!r} bin",
        "neigh_modify delay 0 every 1 check yes",
        f"timestep {scene.dt!r}",
        "fix integrate all nve/sphere",
        f"fix grav all gravity {gmag!r} vector {g[0]!r} {g[1]!r} {g[2]!r}",
        f"fix wz all wall/gran {gran} zplane 0.0 NULL",
        f"fix wx all wall/gran {gran} xplane 0.0 {w!r}",
        f"fix wy all wall/gran {gran} yplane 0.0 {t!r}",
        "thermo_style custom step ke",
        "thermo 1000000",
    ]


def run_lammps_inprocess(scene: Scene, steps: int, warmup: int = 50) -> dict:
    """Time LAMMPS on one rank in this process."""
    _load_mpi()
    from lammps import lammps

    with tempfile.TemporaryDirectory() as tmp:
        data = os.path.join(tmp, "scene.data")
        write_lammps_data(scene, data)
        log = os.path.join(tmp, "log.lammps")
        lmp = lammps(cmdargs=["-log", log, "-screen", "none", "-nocite"])
        try:
            el, ke = _timed_lammps_run(lmp, data, scene, warmup, steps)
        finally:
            lmp.close()
        mem = _lammps_memory_mb(log)
        with open(log) as f:
            phases = lammps_breakdown(f.read())
    return {
        "phases": phases,
        "code": "lammps",
        "workers": 1,
        "n": scene.n,
        "steps": steps,
        "seconds": el,
        "particle_steps_per_s": scene.n * steps / el,
        "peak_rss_mb": _mem_mb(),
        "bytes_per_particle": mem * 2**20 / scene.n,
        "kinetic_energy": ke,
    }


def _timed_lammps_run(lmp, data: str, scene, warmup: int, steps: int) -> tuple[float, float]:
    """Set the scene up in ``lmp``, run ``warmup`` steps, then time ``steps`` steps:
    (wall seconds of the timed run, kinetic energy after it)."""
    lmp.commands_list(lammps_commands(data, scene))
    lmp.command(f"run {warmup}")
    t1 = time.perf_counter()
    lmp.command(f"run {steps}")
    return time.perf_counter() - t1, float(lmp.get_thermo("ke"))


def _lammps_memory_mb(log: str) -> float:
    """LAMMPS's own "Per MPI rank memory allocation" (max, MB) of the last run in a log."""
    val = float("nan")
    try:
        with open(log) as f:
            for line in f:
                if line.startswith("Per MPI rank memory allocation"):
                    val = float(line.split("=")[1].split()[2])
    except (OSError, IndexError, ValueError):
        pass
    return val


def run_lammps_mpi(scene: Scene, steps: int, ranks: int, warmup: int = 50) -> dict:
    """Time LAMMPS on ``ranks`` MPI ranks (``mpirun -np ranks python -m
    heapflow.bench``)."""
    if ranks == 1:
        return run_lammps_inprocess(scene, steps, warmup)
    mpirun = os.path.join(os.path.dirname(sys.executable), "mpirun")
    if not os.path.exists(mpirun):
        import shutil

        mpirun = shutil.which("mpirun") or shutil.which("mpiexec")
    if not mpirun:
        raise HeapflowError("bench: mpirun not found (install lammps[mpi])")
    with tempfile.TemporaryDirectory() as tmp:
        data = os.path.join(tmp, "scene.data")
        write_lammps_data(scene, data)
        spec = os.path.join(tmp, "scene.npz")
        np.savez(spec, box=scene.box, dt=scene.dt, gravity=np.asarray(scene.gravity),
                 radius=scene.radius)  # fmt: skip
        env = dict(os.environ)
        lib = os.path.join(sys.prefix, "lib")
        env["LD_LIBRARY_PATH"] = lib + os.pathsep + env.get("LD_LIBRARY_PATH", "")
        cmd = [mpirun, "-np", str(ranks), sys.executable, "-m", "heapflow.bench",
               data, spec, str(steps), str(warmup)]  # fmt: skip
        out = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=3600)
        if out.returncode != 0:
            raise HeapflowError(f"bench: LAMMPS under mpirun failed: {out.stderr.strip()[-300:]}")
        res = json.loads(out.stdout.strip().splitlines()[-1])
    res.update({"code": "lammps", "workers": ranks, "n": scene.n, "steps": steps,
                "particle_steps_per_s": scene.n * steps / res["seconds"]})  # fmt: skip
    return res


def _mpi_worker(data, spec, steps, warmup) -> None:
    _load_mpi()
    from lammps import lammps

    z = np.load(spec)
    scene = Scene(np.zeros((0, 3)), z["radius"], np.zeros((0, 3)), z["box"], float(z["dt"]),
                  tuple(z["gravity"]))  # fmt: skip
    log = os.path.join(os.path.dirname(spec), "log.lammps")
    lmp = lammps(cmdargs=["-log", log, "-screen", "none", "-nocite"])
    el, ke = _timed_lammps_run(lmp, data, scene, warmup, steps)
    rank = lmp.extract_setting("world_rank")
    mem = _mem_mb()
    lmp.close()
    if rank == 0:
        with open(log) as f:
            phases = lammps_breakdown(f.read())
        print(
            json.dumps(
                {"seconds": el, "kinetic_energy": ke, "peak_rss_mb_rank0": mem, "phases": phases}
            )
        )


def compare(n: int, steps: int, threads: int = 1, lammps: bool = True, phases: bool = True) -> dict:
    """Our engine and (optionally) LAMMPS on the same scene with ``threads`` threads /
    MPI ranks: particle-steps per second of each, their ratio and the details of each
    run. Returns {"ours", "lammps", "ratio", "n", "details"}; with ``phases``, our run's
    details carry a "phases" breakdown (:func:`phase_breakdown`, a second run of the same
    steps) and LAMMPS's its own timing table."""
    if steps < 1:
        raise HeapflowError(f"bench: --steps must be >= 1, got {steps}")
    if threads < 1:
        raise HeapflowError(f"bench: --threads must be >= 1, got {threads}")
    scene = make_scene(n)
    ours = run_ours(scene, steps, threads)
    if phases:
        ours["phases"] = phase_breakdown(scene, steps, threads)
        ours["phases"]["steps"] = steps
    res = {"ours": ours["particle_steps_per_s"], "lammps": None, "ratio": None, "n": scene.n,
           "details": [ours]}  # fmt: skip
    if lammps:
        lm = run_lammps_mpi(scene, steps, threads)
        res["lammps"] = lm["particle_steps_per_s"]
        res["ratio"] = res["ours"] / res["lammps"]
        res["details"].append(lm)
    return res


def cuda_scene(n: int, prep_steps: int = 6000) -> Scene:
    """The bench scene for the GPU engine: on a GPU the bed is compacted on the GPU too
    (the CPU would take hours at 1e6 particles); under numba's CUDA simulator on the
    CPU engine."""
    from .dem.cuda_kernels import SIMULATOR
    from .dem.cuda_simulation import CudaSimulation

    return make_scene(n, prep_steps=prep_steps, prep_class=None if SIMULATOR else CudaSimulation)


def run_cuda(scene: Scene, steps: int, warmup: int = 50, compare_cpu: bool = False,
             threads: int = 1) -> dict:
    """Time the CUDA engine on the scene (``warmup`` untimed steps first: they include
    the kernels' compilation). With ``compare_cpu``, the CPU engine runs the same
    ``warmup + steps`` steps from the same input, and ``max_position_difference`` (m) is
    the largest distance between the two runs' positions of one particle."""
    from .dem import set_threads
    from .dem.cuda_kernels import SIMULATOR
    from .dem.cuda_simulation import CudaSimulation

    set_threads(threads)
    t0 = time.perf_counter()
    sim = _our_sim(scene, CudaSimulation)
    sim.lazy = True
    sim.run(warmup)
    sim.pull()
    t_first = time.perf_counter() - t0
    t1 = time.perf_counter()
    sim.run(steps)
    sim.pull()  # the timed steps end with the state back on the host
    el = time.perf_counter() - t1
    out = {
        "code": "heapflow-cuda",
        "device": "CUDA simulator (CPU)" if SIMULATOR else _device_name(),
        "workers": 1,
        "n": scene.n,
        "steps": steps,
        "seconds": el,
        "particle_steps_per_s": scene.n * steps / el,
        "startup_s": t_first,
        "bytes_per_particle": sim.device_bytes() / scene.n,
        "builds": sim.n_builds,
        "max_position_difference": None,
    }
    if compare_cpu:
        cpu = _our_sim(scene)
        cpu.run(warmup + steps)
        a = cpu.state.position[np.argsort(cpu.state.ids)]
        b = sim.state.position[np.argsort(sim.state.ids)]
        out["max_position_difference"] = float(np.linalg.norm(a - b, axis=1).max())
    return out


def _device_name() -> str:
    from numba import cuda

    dev = cuda.get_current_device()
    name = dev.name.decode() if isinstance(dev.name, bytes) else str(dev.name)
    return f"{name} (compute capability {dev.compute_capability[0]}.{dev.compute_capability[1]})"


def format_phases(details: list[dict]) -> list[str]:
    """The per-phase tables of ``compare``'s details, as text lines (seconds and % of
    each code's total; LAMMPS's sections as its log names them)."""
    lines = []
    for d in details:
        ph = d.get("phases")
        if not ph:
            continue
        if d["code"] == "heapflow":
            total = ph["total"]
            lines.append(
                f"heapflow phases ({d['workers']} thread(s), {d['steps']} steps, "
                f"{ph['builds']} list builds; kernel by kernel, {total:.3f} s):"
            )
            for k in PHASES:
                lines.append(f"  {k:10s} {ph[k]:8.3f} s  {100 * ph[k] / total:5.1f} %")
        else:
            total = sum(ph.values())
            lines.append(f"LAMMPS timing table ({d['workers']} rank(s), {total:.3f} s):")
            for k, v in ph.items():
                lines.append(
                    f"  {k:10s} {v:8.3f} s  {100 * v / total:5.1f} %   (ours: {LAMMPS_SECTIONS[k]})"
                )
    return lines


if __name__ == "__main__":  # the MPI worker
    _mpi_worker(sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]))
