"""Whole-state checkpoints of a heap run: ``RUNDIR/checkpoint/state.h5``.

One HDF5 file (never pickle) holding

* ``/engine/*``: the engine's arrays (:meth:`heapflow.dem.Simulation.checkpoint_arrays`),
  which include the contact history, so the restart is bitwise identical;
* ``/heap/*``: the scene's arrays (sampler window sums, static-bed volume grid, buffered
  rows not yet in run.h5);
* attribute ``meta``: a JSON document with the scalars (step, stage, time origin, feed
  accumulators, the random generator's state, run.h5 row counters).

Written to a temporary name and renamed into place: a crash leaves the previous
checkpoint. Only the latest is kept.
"""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np

from ..errors import DataFileError
from .atomic import atomic_path

CHECKPOINT_NAME = "state.h5"
CHECKPOINT_FORMAT = "heapflow-heap-checkpoint"


def checkpoint_path(rundir: str | Path) -> Path:
    return Path(rundir) / "checkpoint" / CHECKPOINT_NAME


def _write_group(grp, arrays: dict):
    for k, v in arrays.items():
        if isinstance(v, dict):
            _write_group(grp.create_group(k), v)
            continue
        a = np.asarray(v)
        if a.dtype == object:
            raise TypeError(f"checkpoint array {k!r} has dtype object")
        if a.ndim and a.size > 1024:
            grp.create_dataset(k, data=a, compression="gzip", compression_opts=1,
                               shuffle=True)
        else:
            grp.create_dataset(k, data=a)


def _read_group(grp) -> dict:
    out = {}
    for k, v in grp.items():
        out[k] = _read_group(v) if isinstance(v, h5py.Group) else v[()]
    return out


def write_checkpoint(path: str | Path, engine: dict, heap: dict, meta: dict) -> Path:
    """Write a checkpoint atomically (fsync, then rename)."""
    path = Path(path)
    with atomic_path(path, suffix=".h5.tmp") as tmp:
        with h5py.File(tmp, "w") as f:
            f.attrs["format"] = CHECKPOINT_FORMAT
            f.attrs["meta"] = json.dumps(meta)
            _write_group(f.create_group("engine"), engine)
            _write_group(f.create_group("heap"), heap)
        with open(tmp, "rb+") as fh:
            import os

            os.fsync(fh.fileno())
    return path


def read_checkpoint(path: str | Path) -> tuple[dict, dict, dict]:
    """(engine arrays, heap arrays, meta) from a checkpoint file."""
    path = Path(path)
    if not path.is_file():
        raise DataFileError(f"{path}: checkpoint not found")
    try:
        with h5py.File(path, "r") as f:
            if f.attrs.get("format") != CHECKPOINT_FORMAT:
                raise DataFileError(f"{path}: not a heapflow heap checkpoint")
            meta = json.loads(f.attrs["meta"])
            return _read_group(f["engine"]), _read_group(f["heap"]), meta
    except (OSError, KeyError, ValueError) as exc:
        raise DataFileError(f"{path}: unreadable checkpoint ({exc})") from None
