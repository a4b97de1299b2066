"""``heapflow export RUNDIR --format lammps-dump|vtk|gsd``: snapshots for OVITO, ParaView."""

from __future__ import annotations

from pathlib import Path

import typer

from ..workflows import export_run


def register(app: typer.Typer) -> None:
    @app.command("export")
    def export_cmd(
        rundir: Path = typer.Argument(..., help="Run directory (with run.h5)."),
        fmt: str = typer.Option(..., "--format", help="lammps-dump, vtk or gsd."),
        output: Path = typer.Option(None, "-o", "--output",
                                    help="Folder to write (default RUNDIR/export)."),
        no_static: bool = typer.Option(False, "--no-static",
                                       help="Leave out the static-bed record."),
    ):
        """Export a run's particle snapshots for OVITO (LAMMPS dump) or ParaView (VTK)."""
        path = export_run(rundir, fmt, output, include_static=not no_static)
        typer.echo(f"wrote {path}")
