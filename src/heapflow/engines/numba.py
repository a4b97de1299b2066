"""Our numba CPU engine (:mod:`heapflow.dem`) behind the :class:`~heapflow.engines.Engine`
interface."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .base import EngineSetup, in_region


class NumbaEngine:
    """:class:`heapflow.dem.Simulation` as an :class:`~heapflow.engines.Engine`.

    The simulation keeps particles in its own row order (re-sorted by cell); ``gather``
    returns them in id order, the order every scene operation uses."""

    name = "numba"
    #: Checkpoints this engine continues: its own and the GPU engine's (the same arrays).
    reads = ("numba", "cuda")
    is_root = True
    event_stride = 1
    checkpoint_file = "state.h5"

    def __init__(self, sim, threads: int | None = None):
        self.sim = sim
        self.threads = threads
        if threads:
            from .. import dem

            dem.set_threads(threads)

    # --- creation -----------------------------------------------------------------------
    @classmethod
    def simulation_class(cls):
        """The :class:`heapflow.dem.Simulation` (sub)class this engine drives."""
        from ..dem import Simulation

        return Simulation

    @classmethod
    def _engine_for(cls, sim, setup: EngineSetup) -> NumbaEngine:
        """The engine around a new or restored simulation (a subclass may configure it)."""
        eng = cls(sim, setup.threads)
        eng.density = float(setup.density)
        return eng

    @classmethod
    def create(cls, setup: EngineSetup) -> NumbaEngine:
        """A new engine with the setup's walls, material, gravity and initial particles."""
        from .. import dem

        sim = cls.simulation_class()(dem.State(), setup.material, setup.walls, dt=setup.dt,
                                     gravity=setup.gravity)  # fmt: skip
        eng = cls._engine_for(sim, setup)
        if len(setup.initial_radius):
            eng.add_particles(setup.initial_position, setup.initial_radius)
        return eng

    @classmethod
    def restore(cls, setup: EngineSetup, checkpoint_dir: Path, arrays: dict,
                meta: dict) -> NumbaEngine:
        """The engine saved by :meth:`save` (``arrays``), bitwise as it was."""
        return cls._engine_for(cls.simulation_class().from_checkpoint_arrays(arrays), setup)

    # --- the interface ------------------------------------------------------------------
    @property
    def dt(self) -> float:
        return self.sim.dt

    @property
    def step(self) -> int:
        return self.sim.step

    @property
    def time(self) -> float:
        return self.sim.time

    @property
    def steps_per_second(self) -> float:
        return self.sim.steps_per_second

    def advance(self, n_steps: int) -> int:
        return self.sim.run(n_steps)

    def gather(self, names: Sequence[str], region=None) -> dict[str, np.ndarray]:
        st = self.sim.state
        if region is not None:
            # select first, then sort only those (the feed asks for its insertion slab at
            # every insertion: sorting all ids there cost 2.4 % of a 30 cm heap run)
            rows = np.flatnonzero(in_region(st.position, region))
            order = rows[np.argsort(st.ids[rows], kind="stable")]
        else:
            order = np.argsort(st.ids, kind="stable")
        return {k: getattr(st, k)[order].copy() for k in names}

    def add_particles(self, position, radius, velocity=None, ids=None) -> None:
        self.sim.add_particles(position, radius, velocity=velocity, density=self.density,
                               ids=ids)

    def remove_particles(self, ids) -> None:
        self.sim.remove_particles(np.asarray(ids, dtype=np.int64))

    def freeze(self, ids, frozen: bool) -> None:
        self.sim.freeze(np.asarray(ids, dtype=np.int64), frozen)

    def contacts(self) -> dict[str, np.ndarray]:
        """The particle-particle contact forces of the last step (an optional part of the
        interface): ``ids_a``, ``ids_b`` (ids_a < ids_b) and ``force (P,3)`` (N, on a from
        b), sorted by (ids_a, ids_b)."""
        a, b, f = self.sim.contact_forces()
        return {"ids_a": a, "ids_b": b, "force": f}

    def counters(self) -> dict[str, int]:
        st = self.sim.state
        return {"live": int(st.n), "frozen": int(st.frozen.sum()),
                "rebuilds": int(self.sim.n_builds)}

    def memory_bytes(self) -> int:
        return int(self.sim.memory_bytes())

    def save(self, checkpoint_dir: Path) -> tuple[dict[str, np.ndarray], dict]:
        return self.sim.checkpoint_arrays(), {}

    def agree_max(self, value: float) -> float:
        return float(value)

    def close(self) -> None:
        pass
