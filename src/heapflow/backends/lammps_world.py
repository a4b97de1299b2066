"""Collective decisions across the ranks of a LAMMPS run driven from Python
(:mod:`heapflow.backends.lammps`): every rank runs the same driver, and what one rank
decides (when to stop, the largest overlap, the contact list) all must know."""

from __future__ import annotations

from .lammps_env import LammpsError


class World:
    """Collective decisions across ranks: ``MPI_Allreduce`` on LAMMPS's own communicator
    through mpi4py (whatever MPI LAMMPS was built with: MPICH, Open MPI, a cluster's);
    only when mpi4py is not importable, through ctypes on the MPI library LAMMPS loaded
    with MPICH's ABI handles (MPICH and its derivatives only). A no-op on one rank.
    ``backend``: "mpi4py", "ctypes" or "none"."""

    MPI_COMM_WORLD = 0x44000000  # MPICH ABI (the ctypes fallback only)
    MPI_DOUBLE = 0x4C00080B
    MPI_MAX = 0x58000001

    def __init__(self, lmp):
        self.rank = int(lmp.extract_setting("world_rank"))
        self.size = int(lmp.extract_setting("world_size"))
        self._comm = self._lib = None
        self.backend = "none"
        if self.size == 1:
            return
        try:
            from mpi4py import MPI
        except ImportError:
            MPI = None
        if MPI is not None:
            comm = lmp.get_mpi_comm() if getattr(lmp, "has_mpi4py", False) else None
            self._comm = comm if comm is not None else MPI.COMM_WORLD
            self._max_op = MPI.MAX
            self.backend = "mpi4py"
            return
        self._init_ctypes()

    def _init_ctypes(self) -> None:
        import ctypes

        from .lammps_env import find_mpi_library

        lib = find_mpi_library()
        if lib is None or "libmpi.so.12" not in lib.name:
            raise LammpsError(
                f"{self.size} MPI ranks need mpi4py for their collective decisions (the "
                f"MPI library {lib or 'of LAMMPS'} is not MPICH's): pip install mpi4py")
        self._lib = ctypes.CDLL(str(lib))
        self._ct = ctypes
        self.backend = "ctypes"

    def max(self, value: float) -> float:
        if self._comm is not None:
            return float(self._comm.allreduce(float(value), op=self._max_op))
        if self._lib is None:
            return float(value)
        ct = self._ct
        s, r = ct.c_double(float(value)), ct.c_double(0.0)
        rc = self._lib.MPI_Allreduce(ct.byref(s), ct.byref(r), 1, ct.c_int(self.MPI_DOUBLE),
                                     ct.c_int(self.MPI_MAX), ct.c_int(self.MPI_COMM_WORLD))
        if rc != 0:
            raise LammpsError(f"MPI_Allreduce failed (code {rc})")
        return r.value

    def allgather(self, obj) -> list:
        """Every rank's ``obj``, in rank order, on every rank (mpi4py only; one rank: [obj])."""
        if self._comm is not None:
            return self._comm.allgather(obj)
        if self.size == 1:
            return [obj]
        raise LammpsError("gathering across ranks needs mpi4py: pip install mpi4py")
