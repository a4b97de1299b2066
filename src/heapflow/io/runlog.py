"""``RUNDIR/log.txt``: the human-readable log of a run, one time-stamped line an event."""

from __future__ import annotations

import datetime as _dt
from pathlib import Path


def append_log(rundir: str | Path, msg: str, prefix: str = "") -> None:
    """Append ``<UTC time>  <prefix><msg>`` to ``rundir/log.txt``."""
    stamp = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M:%S")
    with open(Path(rundir) / "log.txt", "a") as fh:
        fh.write(f"{stamp}  {prefix}{msg}\n")
