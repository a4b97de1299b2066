"""Provenance of heapflow's outputs: what made a file, with which code, where and when.

:func:`provenance` returns a plain dict (JSON-serialisable)::

    {"heapflow_version": "0.1.0", "git_commit": "ab74c05..." | None, "git_dirty": bool | None,
     "python": "3.11.7", "numpy": ..., "numba": ..., "h5py": ..., "lammps": ... | None,
     "command_line": ["heapflow", "analyze", ...], "host": "node17",
     "time_utc": "2025-01-01T12:00:00Z", "config": {...} (when given), "seed": 1 (when given)}

Library versions come from the installed distributions' metadata (``importlib.metadata``),
so nothing is imported (LAMMPS is never started). The command line is ``sys.argv``: what
was typed for the ``heapflow`` console script (an in-process call of
:func:`heapflow.cli.main` records the host program's ``sys.argv``). ``git_commit`` is
``git rev-parse HEAD`` of the repository the ``heapflow`` package is imported from, when
that repository is heapflow's own (an editable install); None for an installed wheel or
without git.

Helpers attach it to each kind of output:

* :func:`netcdf_attrs`: attributes for a netCDF file (``provenance`` as a JSON string,
  ``heapflow_version``, ``git_commit`` and a ``history`` line); used by
  :func:`heapflow.io.netcdf.write_fields`;
* :func:`with_provenance`: a copy of a JSON document (the fit) with a ``provenance`` key;
* :func:`figure_metadata`: ``savefig(metadata=...)`` for PNG, PDF and SVG.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import platform
import socket
import subprocess
import sys
from functools import lru_cache
from pathlib import Path
from typing import Any

#: Distributions whose versions are recorded (None when not installed).
LIBRARIES = ("numpy", "numba", "h5py", "scipy", "xarray", "netCDF4", "matplotlib", "lammps")

#: The attribute that holds the JSON provenance in netCDF files and figure metadata.
ATTRIBUTE = "provenance"


def _dist_version(name: str) -> str | None:
    from importlib import metadata

    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def heapflow_version() -> str:
    """The installed heapflow version (``0+unknown`` when not installed)."""
    return _dist_version("heapflow") or "0+unknown"


def _git(args: list[str], cwd: Path) -> str | None:
    try:
        out = subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True,
                             timeout=10, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


@lru_cache(maxsize=1)
def git_state() -> tuple[str | None, bool | None]:
    """(commit, dirty) of heapflow's own git checkout, or (None, None).

    The repository is the one that holds the imported package's source folder, and only
    when its top level holds ``src/heapflow`` (so a wheel inside some other repository
    reports None, not that repository's commit). ``dirty``: tracked files differ from
    HEAD."""
    pkg = Path(__file__).resolve().parent
    top = _git(["rev-parse", "--show-toplevel"], pkg)
    if top is None or (Path(top) / "src" / "heapflow").resolve() != pkg:
        return None, None
    commit = _git(["rev-parse", "HEAD"], pkg)
    if commit is None:
        return None, None
    status = _git(["status", "--porcelain", "--untracked-files=no"], pkg)
    return commit, (bool(status) if status is not None else None)


def utc_now() -> str:
    """The current UTC time, ISO 8601 to the second, with a ``Z``."""
    return _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def _plain_config(config: Any) -> Any:
    """A config (pydantic model, dict, path) as JSON-ready data."""
    if config is None:
        return None
    if hasattr(config, "model_dump"):
        try:
            from .config import to_toml_dict

            return to_toml_dict(config)
        except Exception:
            return config.model_dump(mode="json")
    if isinstance(config, os.PathLike):
        return str(config)
    return config


def provenance(command_line: list[str] | None = None, config: Any = None,
               seed: int | None = None) -> dict:
    """What made an output (see the module docstring). ``command_line``: default
    ``sys.argv``; ``config``: the resolved configuration (a pydantic model or a dict);
    ``seed``: the random seed. Keys with no value are left out only for config/seed."""
    commit, dirty = git_state()
    out: dict[str, Any] = {
        "heapflow_version": heapflow_version(),
        "git_commit": commit,
        "git_dirty": dirty,
        "python": platform.python_version(),
    }
    out.update({lib: _dist_version(lib) for lib in LIBRARIES})
    out["command_line"] = [str(a) for a in (sys.argv if command_line is None else command_line)]
    out["host"] = socket.gethostname()
    out["time_utc"] = utc_now()
    if config is not None:
        out["config"] = _plain_config(config)
    if seed is not None:
        out["seed"] = int(seed)
    return out


def to_json(prov: dict) -> str:
    """``prov`` as a compact JSON string (non-JSON values as their ``str``)."""
    return json.dumps(prov, default=str, separators=(",", ":"))


def history_line(prov: dict) -> str:
    """One CF ``history`` line: ``<UTC time>: <command line> (heapflow <version>)``."""
    cmd = " ".join(prov.get("command_line") or []) or "python"
    return f"{prov['time_utc']}: {cmd} (heapflow {prov['heapflow_version']})"


def netcdf_attrs(prov: dict | None = None, previous_history: str | None = None) -> dict:
    """Global attributes for a netCDF file: ``provenance`` (JSON), ``heapflow_version``,
    ``git_commit`` (empty string when unknown: netCDF has no null) and ``history`` (this
    line first, then ``previous_history``)."""
    prov = provenance() if prov is None else prov
    history = history_line(prov)
    if previous_history:
        history = f"{history}\n{previous_history}"
    return {
        ATTRIBUTE: to_json(prov),
        "heapflow_version": prov["heapflow_version"],
        "git_commit": prov.get("git_commit") or "",
        "history": history,
    }


def with_provenance(doc: dict, prov: dict | None = None) -> dict:
    """A shallow copy of the JSON document ``doc`` with ``doc["provenance"]`` set."""
    out = dict(doc)
    out[ATTRIBUTE] = provenance() if prov is None else prov
    return out


def figure_metadata(fmt: str, prov: dict | None = None) -> dict:
    """``savefig(metadata=...)`` for ``fmt`` (png, pdf, svg; {} for others): the
    generator names heapflow's version, and the provenance JSON goes in a free-text field
    (PNG: a ``provenance`` text chunk; PDF: ``Subject``; SVG: ``Description``)."""
    prov = provenance() if prov is None else prov
    software = f"heapflow {prov['heapflow_version']}"
    if prov.get("git_commit"):
        software += f" ({prov['git_commit'][:12]})"
    text = to_json(prov)
    fmt = fmt.lower()
    if fmt == "png":
        return {"Software": software, ATTRIBUTE: text}
    if fmt == "pdf":
        return {"Creator": software, "Subject": text}
    if fmt == "svg":
        return {"Creator": software, "Description": text}
    return {}
