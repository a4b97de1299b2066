"""heapflow.dem: a general discrete-element engine for spheres.

Spring-dashpot normal contacts and Cundall-Strack tangential friction with history
(:mod:`heapflow.dem.contact`), planar walls, velocity-Verlet integration, cell and Verlet
lists, deterministic numba-parallel CPU kernels (:mod:`heapflow.dem.kernels`). It knows
nothing about heaps. See docs/dem.md.

Public API::

    State, Material, PlaneWall, box_walls, Simulation,
    Trigger, Periodic, After, Before, On, Always, Operation, Callback,
    set_threads, get_threads
"""

from .material import Material
from .simulation import Simulation
from .state import State
from .triggers import After, Always, Before, Callback, On, Operation, Periodic, Trigger
from .walls import PlaneWall, box_walls


def set_threads(n: int) -> None:
    """Number of CPU threads the kernels use (results do not depend on it)."""
    import numba

    numba.set_num_threads(int(n))


def get_threads() -> int:
    """Number of CPU threads the kernels use."""
    import numba

    return numba.get_num_threads()


__all__ = [
    "After",
    "Always",
    "Before",
    "Callback",
    "Material",
    "On",
    "Operation",
    "Periodic",
    "PlaneWall",
    "Simulation",
    "State",
    "Trigger",
    "box_walls",
    "get_threads",
    "set_threads",
]
