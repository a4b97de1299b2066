"""Finding LAMMPS: the Python module, its bundled MPI library, ``lmp`` and ``mpirun``.

The PyPI wheel ``lammps[mpi]`` links ``liblammps.so`` against the MPICH wheel's
``libmpi.so.12``, which lives in the environment's ``lib/`` folder, outside the loader's
search path; importing ``lammps`` then fails with ``libmpi.so.12: cannot open shared
object file``. :func:`load_lammps` pre-loads that library (``RTLD_GLOBAL``) so that the
module is found without setting ``LD_LIBRARY_PATH``. The ``lmp`` console script of the wheel
sets ``LD_LIBRARY_PATH`` itself, so ``lmp -in in.heap`` and ``mpirun -np N lmp -in in.heap``
work as they are.

Every problem (module missing, MPI library missing, no GRANULAR package, no ``mpirun``)
is a :class:`LammpsError` with one line that says what to install.

:func:`launcher_command` turns a launcher template (``--launcher "srun -n {np}"``) into the
command that starts the ranks of a multi-rank run.
"""

from __future__ import annotations

import ctypes
import os
import shlex
import shutil
import string
import sys
from functools import lru_cache
from pathlib import Path

from ..errors import ConfigError, HeapflowError

INSTALL_HINT = "install it with: pip install 'heapflow[lammps]' (PyPI lammps[mpi])"


class LammpsError(HeapflowError):
    """LAMMPS is missing or unusable, or a LAMMPS run failed (one line, the LAMMPS error)."""


def _env_dirs() -> list[Path]:
    """Folders where a wheel's binaries and shared libraries live (the environment)."""
    out = []
    for prefix in {sys.prefix, sys.exec_prefix, sys.base_prefix}:
        out.append(Path(prefix))
    return out


def find_mpi_library() -> Path | None:
    """The MPI shared library LAMMPS was linked against, if it is not on the loader path."""
    names = ("libmpi.so.12", "libmpi.so.40", "libmpi.so")
    for d in _env_dirs():
        for name in names:
            p = d / "lib" / name
            if p.is_file():
                return p
    try:  # the mpich wheel's own file list
        from importlib import metadata

        for f in metadata.files("mpich") or []:
            if "libmpi.so" in str(f):
                p = Path(f.locate())
                if p.is_file():
                    return p
    except Exception:
        pass
    return None


@lru_cache(maxsize=1)
def _preload_mpi() -> str | None:
    lib = find_mpi_library()
    if lib is None:
        return None
    try:
        ctypes.CDLL(str(lib), mode=ctypes.RTLD_GLOBAL)
    except OSError as exc:  # pragma: no cover - a broken install
        raise LammpsError(f"cannot load the MPI library {lib} ({exc})") from None
    return str(lib)


def lammps_class():
    """The ``lammps.lammps`` class, with its MPI library found. LammpsError if missing."""
    _preload_mpi()
    try:
        from lammps import lammps
    except ImportError:
        raise LammpsError(f"the LAMMPS Python module is not installed; {INSTALL_HINT}") \
            from None
    except OSError as exc:
        msg = str(exc).splitlines()[0]
        raise LammpsError(
            f"the LAMMPS Python module cannot load its libraries ({msg}); {INSTALL_HINT}"
        ) from None
    return lammps


def new_lammps(log: str | Path | None = None, screen: bool = False):
    """A new LAMMPS instance (on MPI_COMM_WORLD: one rank, or every rank under mpirun).

    ``log``: the LAMMPS log file (None: no log); ``screen``: echo LAMMPS output to stdout.
    Checks that the GRANULAR package is there.
    """
    lammps = lammps_class()
    args = ["-log", str(log) if log else "none"]
    if not screen:
        args += ["-screen", "none"]
    args += ["-nocite"]
    try:
        lmp = lammps(cmdargs=args)
    except Exception as exc:
        raise LammpsError(f"LAMMPS failed to start: {first_error_line(str(exc))}") from None
    if not lmp.has_package("GRANULAR"):
        lmp.close()
        raise LammpsError(
            "this LAMMPS build has no GRANULAR package (needed for pair_style granular and "
            f"fix wall/gran); {INSTALL_HINT}"
        )
    return lmp


def check_lammps() -> dict:
    """Version, packages and MPI of the LAMMPS module; raises LammpsError if unusable."""
    lmp = new_lammps()
    try:
        info = {
            "version": lmp.version(),
            "mpi": bool(lmp.has_mpi_support),
            "granular": lmp.has_package("GRANULAR"),
            "mpi_library": _preload_mpi(),
        }
    finally:
        lmp.close()
    return info


def find_executable(name: str) -> str | None:
    """``lmp``/``mpirun``/``mpiexec``: the environment's bin/ first, then PATH."""
    for d in _env_dirs():
        p = d / "bin" / name
        if p.is_file() and os.access(p, os.X_OK):
            return str(p)
    return shutil.which(name)


def mpirun_command(np: int) -> list[str]:
    """``[mpirun, -np, N]`` for the MPICH that LAMMPS was built with. LammpsError if none."""
    for name in ("mpirun", "mpiexec", "mpiexec.hydra"):
        exe = find_executable(name)
        if exe:
            return [exe, "-np", str(int(np))]
    raise LammpsError(
        f"--np {np} needs mpirun/mpiexec (from the mpich wheel: pip install mpich, or the "
        "cluster's MPI); none found in the environment's bin/ or on PATH"
    )


#: The default launcher template of ``heapflow simulate --engine lammps --np N``.
DEFAULT_LAUNCHER = "{mpirun} -np {np}"

_PLACEHOLDERS = ("np", "mpirun")


def launcher_command(np: int, launcher: str | None = None) -> list[str]:
    """The command words that start ``np`` ranks (the driver's command follows them).

    ``launcher``: a template (default :data:`DEFAULT_LAUNCHER`), e.g. ``"srun -n {np}"``
    or ``"mpiexec -n {np} --bind-to core"``; ``{np}`` is the rank count and ``{mpirun}``
    the environment's mpirun (looked up only when the template names it). It is split
    into words as a shell would, but no shell runs it. ConfigError for a template that
    cannot be split, names another placeholder or whose program is not found.
    """
    template = DEFAULT_LAUNCHER if launcher is None else str(launcher)
    try:
        words = shlex.split(template)
        fields = {f for w in words for _, f, _, _ in string.Formatter().parse(w) if f}
    except ValueError as exc:
        raise ConfigError(f"--launcher {template!r}: {exc}") from None
    if not words:
        raise ConfigError("--launcher: empty (give e.g. 'srun -n {np}')")
    unknown = sorted(fields - set(_PLACEHOLDERS))
    if unknown:
        raise ConfigError(f"--launcher {template!r}: unknown placeholder {{{unknown[0]}}} "
                          "(use {np} and {mpirun})")
    mpirun = mpirun_command(np)[0] if "mpirun" in fields else ""
    cmd = [w.format(np=int(np), mpirun=mpirun) for w in words]
    exe = cmd[0] if os.sep in cmd[0] else find_executable(cmd[0])
    if exe is None or not os.access(exe, os.X_OK) or Path(exe).is_dir():
        raise ConfigError(f"--launcher {template!r}: program {cmd[0]!r} not found "
                          "(or not executable)")
    return [exe, *cmd[1:]]


def lmp_executable() -> str:
    """The ``lmp`` program (the wheel's console script or a cluster build)."""
    exe = find_executable("lmp") or shutil.which("lmp_mpi") or shutil.which("lmp_serial")
    if exe is None:
        raise LammpsError(f"no 'lmp' executable found; {INSTALL_HINT}")
    return exe


def first_error_line(text: str) -> str:
    """The first ``ERROR`` line LAMMPS printed (or the first line of ``text``)."""
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    for ln in lines:
        if "ERROR" in ln:
            return ln
    return lines[0] if lines else "unknown error"
