"""Our engine on a CUDA GPU (numba-cuda) behind the :class:`~heapflow.engines.Engine`
interface: :class:`heapflow.dem.cuda_simulation.CudaSimulation` in lazy mode, so that the
state stays on the device between the scene's events and comes back only for a gather,
an insertion, a freeze, a removal, the contact forces or a checkpoint."""

from __future__ import annotations

from collections.abc import Sequence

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
    def simulation_class(cls):
        from ..dem.cuda_simulation import CudaSimulation

        return CudaSimulation

    @classmethod
    def _engine_for(cls, sim, setup: EngineSetup) -> CudaEngine:
        sim.lazy = True  # the state stays on the device between the scene's events
        return super()._engine_for(sim, setup)

    def gather(self, names: Sequence[str], region=None) -> dict[str, np.ndarray]:
        if region is not None:  # e.g. the feed's insertion slab: selected on the device
            lo, hi = (np.asarray(b, dtype=float) for b in region)
            return self.sim.gather_region(tuple(names), lo, hi)
        self.sim.pull_state()  # read only: the lists stay on the device
        return super().gather(names, region)

    def memory_bytes(self) -> int:
        """Bytes held on the device (the host keeps a mirror of the same size)."""
        return int(self.sim.device_bytes())
