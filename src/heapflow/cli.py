"""The ``heapflow`` command line.

Sub-commands live in :mod:`heapflow.commands`; each module there has ``register(app)``.
Every user-facing error (:class:`heapflow.errors.HeapflowError`) becomes one line on
stderr; nothing half-written is left behind. Exit statuses (:data:`EXIT_STATUS_HELP`):
0 success, 1 a run or analysis that failed, 2 a usage or input error (also a missing
optional dependency), 130 interrupted (a DEM run writes its checkpoint first).
"""

from __future__ import annotations

import importlib
import sys

import typer

from . import __version__
from .errors import HeapflowError

#: Modules of :mod:`heapflow.commands` whose commands the CLI offers, in help order.
COMMAND_MODULES = [
    "demo",
    "model",
    "analyze",
    "fit",
    "figures",
    "video",
    "simulate",
    "export",
    "steady",
    "lammps",
    "bench",
    "study",
]

#: The exit statuses, as ``heapflow --help`` and README.md state them.
EXIT_STATUS_HELP = (
    "Exit status: 0 success; 1 a run or analysis that failed (e.g. 'heapflow steady' on "
    "a heap that is not steady); 2 a usage or input error, or a missing optional "
    "dependency; 130 interrupted (Ctrl-C or SIGTERM; a DEM run writes its checkpoint "
    "first: continue with --resume)."
)

#: Optional dependencies and the extra that installs them.
OPTIONAL_EXTRAS = {"imageio": "video", "imageio_ffmpeg": "video", "av": "video",
                   "lammps": "lammps", "mpi4py": "lammps", "pde": "bench",
                   "distributed": "study", "dask": "study", "dask_jobqueue": "study"}

app = typer.Typer(
    name="heapflow",
    help="Transient granular flow in quasi-2D bounded heaps: DEM, measurement, models.",
    epilog=EXIT_STATUS_HELP,
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode="markdown",
)


def _version(value: bool):
    if value:
        typer.echo(f"heapflow {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version."
    ),
):
    """heapflow: bounded-heap DEM, fields, fits and continuum models."""


def _no_flag_type_markers() -> None:
    """Show no type (typer's "<bool>") beside switches such as --quiet in --help."""
    from typer.core import TyperOption

    if getattr(TyperOption.display_type_rich, "_heapflow", False):
        return
    plain = TyperOption.display_type_rich

    def display_type_rich(self, ctx):
        return None if self.is_flag else plain(self, ctx)

    display_type_rich._heapflow = True
    TyperOption.display_type_rich = display_type_rich


_no_flag_type_markers()

for _name in COMMAND_MODULES:
    importlib.import_module(f"heapflow.commands.{_name}").register(app)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script. Returns the exit status."""
    import os

    if "MPLBACKEND" not in os.environ and not (os.environ.get("DISPLAY")
                                               or os.environ.get("WAYLAND_DISPLAY")):
        os.environ["MPLBACKEND"] = "Agg"  # headless and no backend chosen: figures to files
    from .io.store import write_failures

    failures_before = write_failures()
    try:
        app(args=argv, prog_name="heapflow", standalone_mode=True)
    except HeapflowError as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f"heapflow: error: {msg}", file=sys.stderr)
        from .io.store import write_failures

        if argv is None and write_failures() > failures_before:
            # the console script after a failed run-file write: HDF5 would retry those
            # writes at interpreter exit (and may crash), so leave without that
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(exit_status(exc))
        return exit_status(exc)
    except ModuleNotFoundError as exc:
        line = missing_extra_message(exc)
        if line is None:
            raise
        print(f"heapflow: error: {line}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("heapflow: interrupted", file=sys.stderr)
        return 130
    except SystemExit as exc:
        code = exc.code
        return code if isinstance(code, int) else (0 if code is None else 1)
    return 0


def exit_status(exc: HeapflowError) -> int:
    """130 for an interrupted run, 1 for a run or analysis that failed (an error with
    ``exit_status = 1``, e.g. :class:`heapflow.workflows.RunFailed`, a LAMMPS failure), 2
    for every other user-facing error (bad input, usage)."""
    from .heap.scene import RunInterrupted

    if isinstance(exc, RunInterrupted):
        return 130
    if type(exc).__name__ == "LammpsError":
        return 1
    return int(getattr(exc, "exit_status", 2))


def missing_extra_message(exc: ModuleNotFoundError) -> str | None:
    """One line naming the extra that installs a missing optional module, or None when
    the module is not an optional dependency."""
    top = (exc.name or "").split(".")[0]
    extra = OPTIONAL_EXTRAS.get(top)
    if extra is None:
        return None
    return (f"this needs the optional package {top!r}, which is not installed: "
            f'pip install "heapflow[{extra}]"')


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
