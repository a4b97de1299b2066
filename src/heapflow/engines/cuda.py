"""Our engine on a CUDA GPU (numba-cuda) behind the :class:`~heapflow.engines.Engine`
interface: :class:`heapflow.dem.cuda_simulation.CudaSimulation` in lazy mode, so that the
state stays on the device between the scene's events and comes back only for a gather,
an insertion, a freeze, a removal, the contact forces or a checkpoint."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .base import EngineSetup
from .numba import NumbaEngine


class CudaEngine(NumbaEngine):
    """The GPU engine. Its checkpoints are the CPU engine's (the same arrays in the same
    file, ``state.h5``), so a GPU run can be continued on the CPU and the other way
    round (``reads``)."""

    name = "cuda"
    reads = ("numba", "cuda")

    @classmethod
    def create(cls, setup: EngineSetup) -> CudaEngine:
        from ..dem import State
        from ..dem.cuda_simulation import CudaSimulation

        sim = CudaSimulation(State(), setup.material, setup.walls, dt=setup.dt,
                             gravity=setup.gravity, lazy=True)  # fmt: skip
        eng = cls(sim, setup.threads)
        eng.density = float(setup.density)
        if len(setup.initial_radius):
            eng.add_particles(setup.initial_position, setup.initial_radius)
        return eng

    @classmethod
    def restore(cls, setup: EngineSetup, checkpoint_dir: Path, arrays: dict,
                meta: dict) -> CudaEngine:
        from ..dem.cuda_simulation import CudaSimulation

        sim = CudaSimulation.from_checkpoint_arrays(arrays)
        sim.lazy = True
        eng = cls(sim, setup.threads)
        eng.density = float(setup.density)
        return eng

    def gather(self, names: Sequence[str], region=None) -> dict[str, np.ndarray]:
        if region is not None:  # e.g. the feed's insertion slab: selected on the device
            lo, hi = (np.asarray(b, dtype=float) for b in region)
            return self.sim.gather_region(tuple(names), lo, hi)
        self.sim.pull_state()  # read only: the lists stay on the device
        return super().gather(names, region)

    def memory_bytes(self) -> int:
        """Bytes held on the device (the host keeps a mirror of the same size)."""
        return int(self.sim.device_bytes())
