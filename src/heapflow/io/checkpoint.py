"""Whole-state checkpoints of a heap run: ``RUNDIR/checkpoint/state.h5``.

One HDF5 file (never pickle) holding

* ``/engine/*``: the engine's arrays (:meth:`heapflow.dem.Simulation.checkpoint_arrays`),
  which include the contact history, so the restart is bitwise identical;
* ``/heap/*``: the scene's arrays (sampler window sums, static-bed volume grid, buffered
  rows not yet in run.h5);
* attribute ``meta``: a JSON document with the scalars (step, stage, time origin, feed
  accumulators, the random generator's state, run.h5 row counters).

Written to a temporary name and renamed into place; the one before (``state.prev.h5``) is
kept by a hard link (a copy where the file system has none) made before the rename, so
``state.h5`` is never missing: a crash at any point leaves the newest complete checkpoint
under ``state.h5`` and the one before it under ``state.prev.h5`` (or the same one under
both). A resume reads the newest readable of the two.
"""

from __future__ import annotations

import contextlib
import json
import os
from pathlib import Path

import h5py
import numpy as np

from ..errors import DataFileError, WriteError
from .atomic import atomic_path
from .lock import os_reason
from .rundir import RunDir

CHECKPOINT_NAME = "state.h5"
CHECKPOINT_FORMAT = "heapflow-heap-checkpoint"


def checkpoint_path(rundir: str | Path) -> Path:
    return RunDir(rundir).checkpoint(CHECKPOINT_NAME)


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


def content_digest(meta: str, content) -> str:
    """SHA-256 of a checkpoint's content: its meta document and every array (path such as
    ``engine/position``, dtype, shape, bytes) in sorted path order. ``content``: the
    nested dicts of arrays that are written or were read (``{"engine": ..., "heap":
    ...}``), or an open checkpoint file. Stored as the ``sha256`` attribute and checked
    on reading, so a flipped byte anywhere (in a gzip-compressed array or in an
    uncompressed scalar such as a friction coefficient) is found."""
    import hashlib

    arrays: dict[str, np.ndarray] = {}

    def collect(prefix, node):
        for k, v in node.items():
            if isinstance(v, dict | h5py.Group):
                collect(f"{prefix}{k}/", v)
            else:
                arrays[prefix + k] = np.ascontiguousarray(
                    v[()] if isinstance(v, h5py.Dataset) else np.asarray(v))

    collect("", content)
    h = hashlib.sha256(meta.encode() if isinstance(meta, str) else bytes(meta))
    for name in sorted(arrays):
        a = arrays[name]
        h.update(f"{name}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _read_group(grp) -> dict:
    out = {}
    for k, v in grp.items():
        out[k] = _read_group(v) if isinstance(v, h5py.Group) else v[()]
    return out


def previous_path(path: str | Path) -> Path:
    """Where the checkpoint before the newest is kept (``state.prev.h5``)."""
    path = Path(path)
    return path.with_name(path.stem + ".prev" + path.suffix)


def fsync_path(path: str | Path) -> None:
    """Flush a file's (or a folder's) data to the disk."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def checkpoint_exists(path: str | Path) -> bool:
    """Whether ``path`` or its :func:`previous_path` holds a checkpoint file."""
    path = Path(path)
    return path.is_file() or previous_path(path).is_file()


def write_checkpoint(path: str | Path, engine: dict, heap: dict, meta: dict) -> Path:
    """Write a checkpoint atomically: to a temporary name, fsync; keep the last one as
    :func:`previous_path` (a hard link, or a copy); rename the new one into place; fsync
    the folder. ``path`` exists at every moment once it has been written. A write error
    (a full disk, a quota, an I/O error) is a one-line :class:`DataFileError` and leaves
    the last good checkpoint as it was."""
    path = Path(path)
    try:
        with atomic_path(path, suffix=".h5.tmp") as tmp:
            with h5py.File(tmp, "w") as f:
                f.attrs["format"] = CHECKPOINT_FORMAT
                f.attrs["meta"] = json.dumps(meta)
                _write_group(f.create_group("engine"), engine)
                _write_group(f.create_group("heap"), heap)
                # from the arrays in memory: reading the file back would decompress it all
                f.attrs["sha256"] = content_digest(f.attrs["meta"],
                                                   {"engine": engine, "heap": heap})
            fsync_path(tmp)
            if path.is_file():
                keep_previous(path)
    except OSError as exc:
        raise WriteError(f"{path}: cannot write the checkpoint ({os_reason(exc)}); the "
                            "last good checkpoint is kept") from None
    fsync_path(path.parent)
    return path


def keep_previous(path: Path) -> None:
    """Make :func:`previous_path` a second name of ``path``'s file (a hard link; a copy
    where links are not supported), replacing the one before; ``path`` is not touched."""
    import shutil

    prev = previous_path(path)
    tmp = prev.with_name(f".{prev.name}.link.tmp")
    with contextlib.suppress(FileNotFoundError):
        tmp.unlink()
    try:
        os.link(path, tmp)
    except OSError:
        shutil.copyfile(path, tmp)
        fsync_path(tmp)
    os.replace(tmp, prev)


def remove_stale_temporaries(folder: str | Path) -> list[str]:
    """Delete the temporary files that killed checkpoint writes left in ``folder``
    (``.state.h5.*.h5.tmp``, ``.state.prev.h5.link.tmp``); returns their names."""
    folder = Path(folder)
    gone = []
    if not folder.is_dir():
        return gone
    for p in folder.iterdir():
        if p.name.startswith(".") and p.name.endswith(".tmp") and p.is_file() \
                and not p.is_symlink():
            p.unlink()
            gone.append(p.name)
    return sorted(gone)


def read_latest_checkpoint(path: str | Path) -> tuple[dict, dict, dict, str | None]:
    """The newest readable checkpoint of ``path`` and :func:`previous_path`: (engine
    arrays, heap arrays, meta, note); the note says when the newest was unreadable and the
    previous one was used."""
    try:
        return (*read_checkpoint(path), None)
    except DataFileError as exc:
        prev = previous_path(path)
        if not prev.is_file():
            raise
        try:
            engine, heap, meta = read_checkpoint(prev)
        except DataFileError as exc_prev:
            reason = str(exc_prev).removeprefix(f"{prev}: ")
            raise DataFileError(f"{exc}; and the previous checkpoint {prev.name}: {reason}; "
                                "no checkpoint to resume from (use --overwrite to start "
                                "over)") from None
        return engine, heap, meta, (f"{exc}; resumed from the previous checkpoint "
                                    f"{prev.name} instead")


def read_checkpoint(path: str | Path) -> tuple[dict, dict, dict]:
    """(engine arrays, heap arrays, meta) from a checkpoint file."""
    path = Path(path)
    if not path.is_file():
        raise DataFileError(f"{path}: checkpoint not found")
    try:
        with h5py.File(path, "r") as f:
            if f.attrs.get("format") != CHECKPOINT_FORMAT:
                raise DataFileError(f"{path}: not a heapflow heap checkpoint")
            engine, heap = _read_group(f["engine"]), _read_group(f["heap"])
            stored = f.attrs.get("sha256")
            if stored is not None:
                stored = stored.decode() if isinstance(stored, bytes) else str(stored)
                if stored != content_digest(f.attrs["meta"], {"engine": engine,
                                                             "heap": heap}):
                    raise DataFileError(f"{path}: checksum mismatch (the file was damaged "
                                        "or altered after it was written)")
            return engine, heap, json.loads(f.attrs["meta"])
    except (OSError, KeyError, ValueError) as exc:
        raise DataFileError(f"{path}: unreadable checkpoint ({exc})") from None
