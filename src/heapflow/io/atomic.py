"""Atomic writes: write to a temporary name in the same folder, then rename into place.

A crash or an error leaves the previous good file (or no file), never a half-written one.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path


@contextlib.contextmanager
def atomic_path(path: str | Path, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; on success it is renamed to ``path``.

    On any exception the temporary file is removed and ``path`` is left untouched. An
    output that cannot be placed (its folder cannot be made, is not writable, or ``path``
    is a folder) is a one-line :class:`heapflow.errors.WriteError` before anything is
    written.
    """
    path = Path(path)
    tmp_path = _temporary_beside(path, suffix if suffix is not None else ".tmp")
    # mkstemp creates 0600; give the file the permissions a plain open() would
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp_path, 0o666 & ~umask)
    try:
        yield tmp_path
        os.replace(tmp_path, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp_path.unlink()
        raise


def check_output_path(path: str | Path) -> None:
    """Raise the one-line error :func:`atomic_path` would raise for ``path`` now, before a
    long computation or another output is written (e.g. ``model -o X.nc --plot Y.png``:
    a bad Y must not leave X behind)."""
    _temporary_beside(Path(path), ".check.tmp").unlink()


def _temporary_beside(path: Path, suffix: str) -> Path:
    """A new empty temporary file in ``path``'s folder (made if missing), or the one-line
    WriteError that says why there cannot be one."""
    from ..errors import WriteError
    from .lock import os_reason

    if path.is_dir():
        raise WriteError(f"{path}: is a folder; give a file name for the output")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent)
    except OSError as exc:
        above = next((p for p in path.parents if p.exists()), None)
        why = (f"{above} is a file, not a folder" if above is not None and not above.is_dir()
               else os_reason(exc))
        raise WriteError(f"{path}: cannot write the output here ({why})") from None
    os.close(fd)
    return Path(tmp)


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (fsync before rename)."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())


def atomic_write_text(path: str | Path, text: str) -> None:
    atomic_write_bytes(path, text.encode())


def check_free_space(folder: str | Path, needed: int, what: str,
                     started: bool = True) -> None:
    """A one-line DataFileError when ``folder``'s file system has fewer than ``needed``
    bytes free for ``what``; ``started``: whether there is a run to resume afterwards."""
    import shutil

    from ..errors import WriteError

    free = shutil.disk_usage(folder).free
    if free < needed:
        then = "continue with --resume" if started else "run the command again"
        raise WriteError(f"{folder}: {free / 1e6:.1f} MB free on its disk, about "
                         f"{needed / 1e6:.1f} MB needed for {what}; free space, then {then}")
