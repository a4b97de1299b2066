"""Shared test helpers."""

import copy
import os

import pytest

# The GPU engine's kernels run in numba's CUDA simulator (on the CPU) unless the caller
# asks for a real device with NUMBA_ENABLE_CUDASIM=0 (benchmarks/gpu_check.sh does). Set
# before anything imports numba.cuda, which reads it once.
os.environ.setdefault("NUMBA_ENABLE_CUDASIM", "1")


def _cuda_skip_reason() -> str:
    try:
        from heapflow.dem.cuda_simulation import cuda_available
    except ImportError as exc:
        return f"heapflow's CUDA engine does not import: {exc}"
    ok, why = cuda_available()
    return "" if ok else why


CUDA_SKIP = _cuda_skip_reason()
#: Marks a test that needs the CUDA engine (GPU or simulator).
needs_cuda = pytest.mark.skipif(bool(CUDA_SKIP), reason=CUDA_SKIP or "cuda available")
#: The engines every engine validation test runs on.
ENGINES = ["numba", pytest.param("cuda", marks=needs_cuda)]


def simulation_class(engine: str):
    """The Simulation class of an engine: ``numba`` (CPU) or ``cuda`` (GPU / simulator)."""
    if engine == "cuda":
        from heapflow.dem.cuda_simulation import CudaSimulation

        return CudaSimulation
    from heapflow.dem import Simulation

    return Simulation


def pytest_configure(config):
    config.addinivalue_line(
        "markers", "cuda_slow: the test's CUDA variant belongs to the slow set (the "
        "simulator takes long over it)")


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config, items):
    """The CUDA variant of a test marked ``cuda_slow`` is also marked ``slow``."""
    for item in items:
        spec = getattr(item, "callspec", None)
        if (item.get_closest_marker("cuda_slow") and spec is not None
                and spec.params.get("engine") == "cuda"):
            item.add_marker(pytest.mark.slow)


@pytest.fixture(params=ENGINES)
def engine(request) -> str:
    """The engine a validation test runs on (both, one after the other)."""
    return request.param


@pytest.fixture
def Sim(engine):  # noqa: N802 - a class
    """The Simulation class of the ``engine`` fixture."""
    return simulation_class(engine)

# A heap small and coarse enough (W = 4 cm, t_c = 4e-4 s) to run in seconds: the scene,
# feed, preparation and sampling of a real run, not its physics at the paper's scale.
TINY_HEAP = {
    "geometry": {"width": 0.04, "feed_zone_width": 0.015},
    "feed": {"kind": "step", "q1": 11e-4, "q2": 35e-4, "t_change": 0.0, "ramp": 0.02},
    "contact": {"collision_time": 4e-4},
    "run": {"duration": 0.04, "seed": 0, "threads": 1},
    "preparation": {"base_height": 0.004, "relax_time": 0.01, "duration": 0.08,
                    "steady_window": 0.04},
    "sampling": {"window": 0.02, "interval": 0.005, "snapshot_interval": 0.04},
    "feeder": {"drop_height": 0.03},
}


def tiny_heap_config(**over) -> dict:
    """TINY_HEAP with some sections' keys replaced: tiny_heap_config(run={"seed": 2})."""
    cfg = copy.deepcopy(TINY_HEAP)
    for k, v in over.items():
        cfg[k] = {**cfg.get(k, {}), **v}
    return cfg

