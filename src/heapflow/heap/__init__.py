"""heapflow.heap: the quasi-2D bounded-heap DEM scene.

Box, feed inserter, preparation, static-bed skipping, on-the-fly fields, run store,
checkpoints and resume, on top of :mod:`heapflow.dem`. See docs/heap.md.

    from heapflow.heap import run_heap, load_heap_config
    rundir = run_heap("examples/heap_small.toml", "runs/small", progress=True)
"""

from .config import HeapRunConfig, heap_config_from_dict, load_heap_config
from .run import RunInterrupted, resolve_config, run_heap

__all__ = [
    "HeapRunConfig",
    "RunInterrupted",
    "heap_config_from_dict",
    "load_heap_config",
    "resolve_config",
    "run_heap",
]
