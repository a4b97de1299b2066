"""The LAMMPS driver as a program, for ``mpirun -np N python -m
heapflow.backends.lammps_worker RUNDIR``: every rank runs it, rank 0 writes the run
directory. Started by :func:`heapflow.backends.lammps.run_lammps` with ``np > 1``; it
reports progress and errors on stdout as ``@@progress``/``@@error`` lines.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="heapflow.backends.lammps_worker")
    ap.add_argument("rundir")
    ap.add_argument("--resume", action="store_true")
    ap.add_argument("--size-classes", type=int, default=None)
    ap.add_argument("--checkpoint-interval", type=float, default=None)
    args = ap.parse_args(argv)

    from ..errors import HeapflowError
    from ..heap.run import RunInterrupted
    from .lammps import drive
    from .lammps_contact import DEFAULT_SIZE_CLASSES

    def progress(step, total, natoms, sps, t):
        print(f"@@progress {step} {total} {natoms} {sps:.6g} {t:.9g}", flush=True)

    n_classes = args.size_classes or DEFAULT_SIZE_CLASSES
    try:
        drive(Path(args.rundir), args.resume, n_classes, progress=progress,
               checkpoint_interval=args.checkpoint_interval)
    except RunInterrupted as exc:
        print(f"@@interrupted {exc}", flush=True)
        return 3
    except HeapflowError as exc:
        print(f"@@error {str(exc).splitlines()[0]}", flush=True)
        return 1
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
