"""The ``heapflow`` command line.

Sub-commands live in :mod:`heapflow.commands`; each module there has ``register(app)``.
Every user-facing error (:class:`heapflow.errors.HeapflowError`) becomes one line on
stderr and exit status 2; nothing half-written is left behind.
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
]

app = typer.Typer(
    name="heapflow",
    help="Transient granular flow in quasi-2D bounded heaps: DEM, measurement, models.",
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


for _name in COMMAND_MODULES:
    importlib.import_module(f"heapflow.commands.{_name}").register(app)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script. Returns the exit status."""
    import os

    if "MPLBACKEND" not in os.environ and not (os.environ.get("DISPLAY")
                                               or os.environ.get("WAYLAND_DISPLAY")):
        os.environ["MPLBACKEND"] = "Agg"  # headless and no backend chosen: figures to files
    try:
        app(args=argv, prog_name="heapflow", standalone_mode=True)
    except HeapflowError as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f"heapflow: error: {msg}", file=sys.stderr)
        return 2
    except SystemExit as exc:
        code = exc.code
        return code if isinstance(code, int) else (0 if code is None else 1)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
