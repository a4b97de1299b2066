"""heapflow.engines: what a scene needs from a particle engine, and the engines that
provide it.

:class:`Engine` is the interface (a typed Protocol, SI units); :class:`EngineSetup` is what
a scene hands an engine to start one. Implementations:

* :class:`heapflow.engines.numba.NumbaEngine`: our numba CPU engine (:mod:`heapflow.dem`);
* :class:`heapflow.backends.lammps.LammpsEngine`: LAMMPS in-process or under MPI (its deck
  and MPI launching stay in :mod:`heapflow.backends`).

The bounded-heap scene (:class:`heapflow.heap.scene.HeapScene`) drives any of them through
this interface and never through an engine's internals. docs/architecture.md explains why
the interface sits in its own small package (it is what a GPU engine will implement, and
neither the scene nor the engines may depend on each other).
"""

from .base import PARTICLE_FIELDS, Engine, EngineSetup, box_walls, in_region

__all__ = ["PARTICLE_FIELDS", "Engine", "EngineSetup", "box_walls", "in_region"]
