"""The engines by name, in one place: what ``--engine`` accepts and which class runs it.

``heapflow`` (the default of ``heapflow simulate``) and ``numba`` are our CPU engine,
``cuda`` the same engine on a GPU, ``lammps`` LAMMPS (whose runner also starts MPI ranks:
:func:`heapflow.backends.lammps.run_lammps`)."""

from __future__ import annotations

from ..errors import ConfigError

#: The accepted names and the engine each means.
ENGINE_NAMES = {"heapflow": "numba", "numba": "numba", "cuda": "cuda", "lammps": "lammps"}


def engine_name(name: str) -> str:
    """The engine ``name`` means (``numba``, ``cuda`` or ``lammps``), or a one-line
    ConfigError listing the names."""
    key = str(name).strip().lower()
    if key not in ENGINE_NAMES:
        raise ConfigError(f"--engine: {name!r} is not one of "
                          f"{', '.join(repr(k) for k in ENGINE_NAMES)}")
    return ENGINE_NAMES[key]


def engine_class(name: str):
    """The engine class of ``name`` for the scene's own runner (:func:`heapflow.heap.run
    .run_heap`): NumbaEngine or CudaEngine (checked usable here: a one-line ConfigError
    says why not). LAMMPS has its own runner, which starts its ranks."""
    kind = engine_name(name)
    if kind == "numba":
        from .numba import NumbaEngine

        return NumbaEngine
    if kind == "cuda":
        from ..dem.cuda_simulation import cuda_available
        from .cuda import CudaEngine

        ok, why = cuda_available()
        if not ok:
            raise ConfigError(f"--engine cuda: {why}")
        return CudaEngine
    raise ConfigError("--engine lammps: run it with heapflow.backends.lammps.run_lammps "
                      "(heapflow simulate --engine lammps), which starts LAMMPS's ranks")
