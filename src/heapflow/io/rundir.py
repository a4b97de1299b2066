"""The run directory's layout, written once.

A heap run lives in one folder (any engine):

* ``config.toml`` (:data:`CONFIG_FILE`): the resolved configuration, SI units;
* ``run.h5`` (:data:`RUN_FILE`): sampled fields, feed record, static bed, snapshots
  (:mod:`heapflow.io.store` writes it, :mod:`heapflow.io.runstore` reads it);
* ``log.txt`` (:data:`LOG_FILE`): one line per event (:mod:`heapflow.io.runlog`);
* ``checkpoint/`` (:data:`CHECKPOINT_DIR`): the engine's latest state and the previous
  one (:mod:`heapflow.io.checkpoint`); a branched study run keeps its source's state at
  the change there too;
* ``.lock`` (:data:`heapflow.io.lock.LOCK_NAME`): the writer's lock.

Everything that names one of these uses :class:`RunDir` or the constants.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

from ..errors import ConfigError
from .lock import LOCK_NAME

CONFIG_FILE = "config.toml"
RUN_FILE = "run.h5"
LOG_FILE = "log.txt"
CHECKPOINT_DIR = "checkpoint"
#: The entries a run writes (what ``--overwrite`` may delete).
ENTRIES = frozenset({CONFIG_FILE, RUN_FILE, LOG_FILE, CHECKPOINT_DIR})


@dataclass(frozen=True)
class RunDir:
    """The paths of one run directory."""

    path: Path

    def __init__(self, path: str | Path):
        object.__setattr__(self, "path", Path(path))

    @property
    def config(self) -> Path:
        return self.path / CONFIG_FILE

    @property
    def run_file(self) -> Path:
        return self.path / RUN_FILE

    @property
    def log(self) -> Path:
        return self.path / LOG_FILE

    @property
    def checkpoints(self) -> Path:
        return self.path / CHECKPOINT_DIR

    def checkpoint(self, name: str) -> Path:
        """A file in the checkpoint folder."""
        return self.checkpoints / name


def prepare(rundir: Path, overwrite: bool, known: frozenset[str] = ENTRIES) -> None:
    """Make ``rundir`` ready for a new run: refuse a non-empty one unless ``overwrite``;
    then delete only the entries a run writes (``known``), never anything else."""
    if rundir.exists():
        if not rundir.is_dir():
            raise ConfigError(f"{rundir}: exists and is not a directory")
        entries = [e for e in rundir.iterdir() if e.name != LOCK_NAME]
        if entries and not overwrite:
            raise ConfigError(f"{rundir}: exists; use --resume to continue it or "
                              "--overwrite to start over")
        if entries:
            strange = [e.name for e in entries if e.name not in known
                       and not e.name.startswith(".")]
            if strange and not RunDir(rundir).run_file.exists():
                raise ConfigError(f"{rundir}: does not look like a run directory (holds "
                                  f"{strange[0]!r}); refusing to overwrite it")
            for e in entries:
                if e.name in known or e.name.startswith(f".{RUN_FILE}") or \
                        e.name.startswith(f".{CONFIG_FILE}"):
                    if e.is_dir():
                        shutil.rmtree(e)
                    else:
                        e.unlink()
    rundir.mkdir(parents=True, exist_ok=True)
