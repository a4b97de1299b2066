"""The engine interface a scene drives (SI units throughout).

A scene asks an engine for what it needs *when* it needs it: it advances the engine by a
number of steps, then (at sample, skip, insert, snapshot and checkpoint times only) gathers
particle arrays in id order, adds, removes, freezes or releases particles, and saves the
whole state. Nothing in the interface forces a host round trip per step, so a device
engine can keep all of its state on the device between those calls.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

#: The particle arrays :meth:`Engine.gather` can return (id order): ``ids`` (int64),
#: ``position``, ``velocity`` (m, m/s; (N, 3)), ``angular_velocity`` (rad/s; (N, 3)),
#: ``radius`` (m), ``frozen`` (bool).
PARTICLE_FIELDS = ("ids", "position", "velocity", "angular_velocity", "radius", "frozen")


@dataclass
class EngineSetup:
    """Everything an engine needs to start a scene.

    ``walls``: planar walls (:class:`heapflow.dem.PlaneWall`); ``gravity`` (m/s^2, 3);
    ``material``: the contact law's parameters (:class:`heapflow.dem.Material`); ``dt``
    (s); ``density`` of new particles (kg/m^3); ``threads``: worker threads (None: the
    engine's default); ``initial_position`` (N, 3) m and ``initial_radius`` (N) m: the
    particles present at step 0, in the order their ids are given."""

    walls: list
    gravity: tuple[float, float, float]
    material: object
    dt: float
    density: float
    threads: int | None = None
    initial_position: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    initial_radius: np.ndarray = field(default_factory=lambda: np.zeros(0))


def physics_differences(setup: EngineSetup, arrays: dict) -> list[str]:
    """Where a checkpoint's physics (``arrays``, as :meth:`heapflow.dem.Simulation.
    checkpoint_arrays` writes them) is not ``setup``'s: lines "key: checkpoint value,
    config value" for dt, gravity, every material parameter and the walls. Keys a
    checkpoint does not hold (another engine's) are not compared. Both sides come from
    the same arithmetic, so they are compared exactly."""
    out = []

    def compare(key, saved, wanted):
        saved = np.asarray(saved, dtype=float)
        wanted = np.asarray(wanted, dtype=float)
        same = saved.shape == wanted.shape and bool(
            np.all((saved == wanted) | (np.isnan(saved) & np.isnan(wanted))))
        if not same:
            out.append(f"{key}: {np.array2string(saved, precision=6)} in the checkpoint, "
                       f"{np.array2string(wanted, precision=6)} in the config")

    if "dt" in arrays:
        compare("dt", arrays["dt"], setup.dt)
    if "gravity" in arrays:
        compare("gravity", arrays["gravity"], setup.gravity)
    for key, val in setup.material.to_dict().items():
        if "material." + key in arrays:
            compare("material." + key, arrays["material." + key],
                    np.nan if val is None else float(val))
    for name, attr in (("wall_point", "point"), ("wall_normal", "normal")):
        if name in arrays:
            compare(name, np.asarray(arrays[name]).reshape(-1, 3),
                    np.array([getattr(w, attr) for w in setup.walls]).reshape(-1, 3))
    return out


@runtime_checkable
class Engine(Protocol):
    """A particle engine as a scene sees it.

    Attributes: ``name`` (``"numba"``, ``"lammps"``, ...); ``dt`` (s); ``step`` (steps
    since the engine started, kept across checkpoints); ``time`` (engine time, s);
    ``is_root`` (this process writes the run's files: False on MPI ranks other than 0);
    ``event_stride`` (the scene stops the engine only on multiples of this many steps;
    1 for an engine that can stop anywhere); ``checkpoint_file`` (the name of the scene's
    checkpoint file in ``checkpoint/``); ``steps_per_second`` of the last advance."""

    name: str
    dt: float
    step: int
    time: float
    is_root: bool
    event_stride: int
    checkpoint_file: str
    steps_per_second: float

    # Optional: ``contacts() -> {"ids_a", "ids_b", "force"}``, the particle-particle
    # contact forces of the last step (N, on a from b, ids_a < ids_b); the scene stores
    # them with each snapshot where the engine has it (NumbaEngine does, LammpsEngine not).

    def advance(self, n_steps: int) -> int:
        """Integrate ``n_steps`` steps; returns the number taken."""

    def gather(self, names: Sequence[str], region=None) -> dict[str, np.ndarray]:
        """The live particles' arrays ``names`` (from :data:`PARTICLE_FIELDS`), in
        increasing id order, copied to the host; the same on every rank. ``region``
        (lo (3), hi (3), m; None: everywhere): only the particles whose centre lies in
        that box (a device engine selects them before the copy)."""

    def add_particles(self, position, radius, velocity=None, ids=None) -> None:
        """Add spheres (position (M, 3) m, radius (M) m, velocity (M, 3) m/s, zero spin,
        the setup's density); their ids follow the existing ones in the given order, or
        are ``ids`` (M, int64; ids never given before), which the ballistic feed stream
        needs (our engines take them; the LAMMPS driver, fed from a schedule, does not)."""

    def remove_particles(self, ids) -> None:
        """Remove the particles ``ids`` (their contact history goes with them)."""

    def freeze(self, ids, frozen: bool) -> None:
        """Freeze (held in place, zero velocity, still exerting forces, not integrated)
        or release the particles ``ids``."""

    def counters(self) -> dict[str, int]:
        """``live``, ``frozen`` and ``rebuilds`` (neighbour-list builds so far)."""

    def memory_bytes(self) -> int:
        """Bytes held by the engine's particle and contact arrays."""

    def save(self, checkpoint_dir: Path) -> tuple[dict[str, np.ndarray], dict]:
        """The whole dynamic state, contact history included, as (arrays, meta); an
        engine may also write files of its own into ``checkpoint_dir`` (every rank calls
        it). ``restore`` of the engine's class continues bitwise identically."""

    def agree_max(self, value: float) -> float:
        """The maximum of ``value`` over all ranks (collective; ``value`` on one rank),
        so that every rank takes the same decision."""

    def close(self) -> None:
        """Release the engine's resources."""


def in_region(position: np.ndarray, region) -> np.ndarray:
    """Mask of the centres inside ``region`` = (lo, hi) (m), bounds included."""
    lo, hi = (np.asarray(b, dtype=float) for b in region)
    return np.all((position >= lo) & (position <= hi), axis=1)


def box_walls(width: float, gap: float, height: float) -> list:
    """The six planar walls of the quasi-2D box (m): bottom z = 0, left x = 0, endwall
    x = W, back y = 0, front y = T, ceiling z = H, all with the material's wall friction."""
    from ..dem import PlaneWall as P

    return [
        P((0, 0, 0), (0, 0, 1), name="bottom"),
        P((0, 0, 0), (1, 0, 0), name="left"),
        P((width, 0, 0), (-1, 0, 0), name="endwall"),
        P((0, 0, 0), (0, 1, 0), name="back"),
        P((0, gap, 0), (0, -1, 0), name="front"),
        P((0, 0, height), (0, 0, -1), name="ceiling"),
    ]
