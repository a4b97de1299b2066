"""``heapflow figures FIELDS.nc [--model MODEL.nc|auto] -o FIGDIR``: the paper's figures."""

from __future__ import annotations

from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    @app.command("figures")
    def figures_cmd(
        fields: Path = typer.Argument(..., help="Fields file from 'heapflow analyze'."),
        output: Path = typer.Option(Path("figures"), "-o", "--output",
                                    help="Folder for the PNG and PDF files."),
        model: str = typer.Option(None, help="Model fields (netCDF) to draw against the "
                                  "measurement, or 'auto' to run the moving-front model "
                                  "with the fitted A and the measured angles."),
        method: str = typer.Option("deming", help="Flux-slope fit used for A, B."),
    ):
        """Fig. 1/2-style (wedge) and Fig. 3-style (transition) panels, PNG and PDF
        (surface-only fields, e.g. from video: the wedge panels only)."""
        from ..workflows import make_figures_from

        for p in make_figures_from(fields, output, model=model, method=method):
            typer.echo(f"wrote {p}")
