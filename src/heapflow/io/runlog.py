"""``RUNDIR/log.txt``: the human-readable log of a run, one time-stamped line an event."""

from __future__ import annotations

import datetime as _dt
import os
from pathlib import Path

from .rundir import RunDir


def append_log(rundir: str | Path, msg: str, prefix: str = "") -> None:
    """Append ``<UTC time>  <prefix><msg>`` to ``rundir/log.txt`` as one line (control
    characters in ``msg``, newlines included, are written escaped), never through a
    symbolic link: a crafted run directory cannot make the log write into another file."""
    from ..errors import ConfigError
    from .lock import one_line, os_reason

    stamp = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M:%S")
    text = one_line(f"{prefix}{msg}", limit=None)
    path = RunDir(rundir).log
    try:
        fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_NOFOLLOW
                     | os.O_CLOEXEC, 0o644)
    except OSError as exc:
        raise ConfigError(f"{path}: cannot write the run's log ({os_reason(exc)})") from None
    with os.fdopen(fd, "a") as fh:
        fh.write(f"{stamp}  {text}\n")
