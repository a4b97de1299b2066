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

import os as _os

# numba's OpenMP threads spin while waiting by default; on a shared or oversubscribed
# machine that starves everyone (two threads ran 10x slower than one on a loaded 2-core
# box). Sleep instead unless the user chose otherwise (OMP_WAIT_POLICY=active for a
# dedicated machine).
_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from .material import Material  # noqa: E402
from .simulation import Simulation  # noqa: E402
from .state import State  # noqa: E402
from .triggers import (  # noqa: E402
    After,
    Always,
    AtSteps,
    Before,
    Callback,
    On,
    Operation,
    Periodic,
    Trigger,
    fired,
)
from .walls import PlaneWall, box_walls  # noqa: E402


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
    "AtSteps",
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
    "fired",
    "get_threads",
    "set_threads",
]
