"""The study's state: one JSON file, ``DIR/study.json``, written atomically.

It records every run the study made (its kind, its config's digest, whether it finished
and the SHA-256 of its run.h5 then) and every analysis result with the digest of what it
was computed from (the inputs, the options and heapflow's source: :func:`code_digest`),
so that a re-run skips finished runs, resumes interrupted ones and redoes only the
analysis whose inputs or code changed.
"""

from __future__ import annotations

import functools
import hashlib
import json
from pathlib import Path

from ..errors import DataFileError
from ..io.atomic import atomic_write_text

STATE_NAME = "study.json"
STATE_FORMAT = "heapflow-study-1"


def file_digest(path: str | Path) -> str:
    """SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


@functools.lru_cache(maxsize=1)
def code_digest() -> str:
    """SHA-256 of heapflow's own source (every .py file of the installed package, by
    path and bytes): part of every analysis result's key, so that a result computed by
    other code (a new version, an edited working tree) is computed again, not reused."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        h.update(str(path.relative_to(root)).encode() + b"\0")
        h.update(path.read_bytes() + b"\0")
    return h.hexdigest()


def json_digest(obj) -> str:
    """SHA-256 of an object's canonical JSON (sorted keys)."""
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()


class StudyState:
    """``runs``: name -> {kind, config_digest, status ("started" | "done"), run_digest,
    wall_s}; ``analysis``: key -> {digest, file}. :meth:`save` writes the file
    atomically."""

    def __init__(self, path: Path, data: dict | None = None):
        self.path = Path(path)
        data = data or {}
        self.runs: dict[str, dict] = dict(data.get("runs", {}))
        self.analysis: dict[str, dict] = dict(data.get("analysis", {}))
        self.study: dict = dict(data.get("study", {}))

    @classmethod
    def load(cls, path: str | Path) -> StudyState:
        path = Path(path)
        if not path.is_file():
            return cls(path)
        try:
            data = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise DataFileError(f"{path}: unreadable study state ({exc})") from None
        if data.get("format") != STATE_FORMAT:
            raise DataFileError(f"{path}: not a heapflow study state file")
        return cls(path, data)

    def save(self) -> None:
        atomic_write_text(self.path, json.dumps(
            {"format": STATE_FORMAT, "study": self.study, "runs": self.runs,
             "analysis": self.analysis}, indent=1, sort_keys=True) + "\n")
