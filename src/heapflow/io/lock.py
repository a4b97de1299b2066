"""A lock on a run directory for the whole of a run (``RUNDIR/.lock``).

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
    ``lock.note`` says whether a stale lock was taken over."""

    def __init__(self, rundir: str | Path):
        self.rundir = Path(rundir)
        self.path = self.rundir / LOCK_NAME
        self.note: str | None = None
        self._fh = None

    def acquire(self) -> RunLock:
        if self.rundir.exists() and not self.rundir.is_dir():
            raise ConfigError(f"{self.rundir}: exists and is not a directory")
        self.rundir.mkdir(parents=True, exist_ok=True)
        fh = open(self.path, "a+")  # noqa: SIM115 - held for the whole run
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _describe(_read(self.path))
            fh.close()
            raise ConfigError(f"{self.rundir}: in use by another heapflow run ({holder}); "
                              "wait for it to finish or stop it first") from None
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
    if not info:
        return "holder unknown"
    return (f"pid {info.get('pid')} on {info.get('host')} since "
            f"{info.get('started')}")
