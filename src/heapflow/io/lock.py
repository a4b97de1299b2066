"""A lock on a run directory for the whole of a run (``RUNDIR/.lock``), and on a study's
folder for the whole of a ``heapflow study`` (``RunLock(DIR, what="study")``).

The lock is an advisory ``fcntl.flock`` on ``RUNDIR/.lock``, held from before the directory
is prepared until the run ends. The file holds the holder's pid, host and start time
(JSON). The kernel releases the lock when its process dies, so a lock whose flock can be
taken is free; if the file still names a holder, that holder died and the lock is taken
over with a note.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import fcntl
import json
import os
import socket
from pathlib import Path

from ..errors import ConfigError

LOCK_NAME = ".lock"


class RunLock:
    """``with RunLock(rundir) as lock:`` holds the run directory's lock (creating the
    directory); a second holder gets a one-line :class:`ConfigError` naming the first.
    ``lock.note`` says whether a stale lock was taken over. ``shared``: a reader's lock
    (a branch copying the folder's checkpoint at the change): any number of readers at
    once, none while a run writes the folder, and no run while one reads; a reader leaves
    the holder record alone."""

    def __init__(self, rundir: str | Path, what: str = "run", shared: bool = False):
        self.rundir = Path(rundir)
        #: what holds the lock, for the message a second holder gets ("run", "study")
        self.what = what
        self.shared = bool(shared)
        self.path = self.rundir / LOCK_NAME
        self.note: str | None = None
        self._fh = None

    def acquire(self) -> RunLock:
        if self.rundir.exists() and not self.rundir.is_dir():
            raise ConfigError(f"{self.rundir}: exists and is not a directory")
        try:
            self.rundir.mkdir(parents=True, exist_ok=True)
            # never through a symbolic link: a crafted run directory's .lock could point
            # at any file the user can write, which the truncate below would empty
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC,
                         0o644)
        except OSError as exc:
            raise ConfigError(f"{self.rundir}: cannot create or use the run directory "
                              f"({os_reason(exc)})") from None
        fh = os.fdopen(fd, "r+")
        try:
            fcntl.flock(fh.fileno(), (fcntl.LOCK_SH if self.shared else fcntl.LOCK_EX)
                        | fcntl.LOCK_NB)
        except BlockingIOError:
            record = _read(self.path)
            holder = _describe(record) if record else "branches reading it"
            fh.close()
            raise ConfigError(f"{self.rundir}: in use by another heapflow {self.what} "
                              f"({holder}); wait for it to finish or stop it first") from None
        if self.shared:  # readers share the lock: the record stays the last writer's
            self._fh = fh
            return self
        old = _read(self.path)
        if old.get("pid"):
            self.note = f"took over a stale lock ({_describe(old)}, no longer running)"
        fh.seek(0)
        fh.truncate()
        fh.write(json.dumps({"pid": os.getpid(), "host": socket.gethostname(),
                             "started": _dt.datetime.now(_dt.UTC).isoformat(
                                 timespec="seconds")}))
        fh.flush()
        self._fh = fh
        return self

    def release(self) -> None:
        if self._fh is None:
            return
        if not self.shared:
            with contextlib.suppress(OSError):
                self._fh.seek(0)
                self._fh.truncate()
                self._fh.flush()
        fcntl.flock(self._fh.fileno(), fcntl.LOCK_UN)
        self._fh.close()
        self._fh = None

    def __enter__(self) -> RunLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


def _read(path: Path) -> dict:
    try:
        return json.loads(path.read_text() or "{}")
    except (OSError, ValueError):
        return {}


def _describe(info: dict) -> str:
    """The holder, from the lock's record; every field escaped to one short line (the
    record may have been written by anyone)."""
    if not info:
        return "holder unknown"
    return (f"pid {one_line(info.get('pid'))} on {one_line(info.get('host'))} since "
            f"{one_line(info.get('started'))}")


def one_line(value, limit: int | None = 80) -> str:
    """``value`` as text with control characters (newlines included) escaped and cut to
    ``limit`` characters (None: not cut): safe to write into a log line or a message."""
    text = str(value)
    text = "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)
    return text if limit is None or len(text) <= limit else text[:limit] + "..."


def os_reason(exc: OSError) -> str:
    """An OSError as 'ENOENT: No such file or directory' (or its text)."""
    import errno

    name = errno.errorcode.get(exc.errno or 0, "")
    if exc.errno == errno.ELOOP:
        return "ELOOP: it is a symbolic link; a run directory's files must be its own"
    return f"{name}: {exc.strerror}" if name and exc.strerror else str(exc)
