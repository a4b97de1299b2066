"""``heapflow fit fields.nc [--json]``: A, B, C, front exponent, mean slopes."""

from __future__ import annotations

import json
from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    @app.command("fit")
    def fit_cmd(
        fields: Path = typer.Argument(..., help="Fields file from 'heapflow analyze'."),
        as_json: bool = typer.Option(False, "--json", help="Print JSON (numbers with units) on "
                                     "stdout instead of a table."),
        output: Path = typer.Option(None, "-o", "--output", help="Also write the JSON here."),
        method: str = typer.Option("deming", help="Flux-slope fit reported as A, B: deming "
                                   "| ols_q_on_slope | ols_slope_on_q (all are computed)."),
        include_feed_zone: bool = typer.Option(False, "--include-feed-zone",
                                               help="Use the feed zone in the flux-slope fit."),
        deming_ratio: float = typer.Option(None, help="Error-variance ratio var(q)/var(dh/dx) "
                                           "((m^2/s)^2); default: from frame-to-frame noise."),
        ci: str = typer.Option("formal", help="formal | bootstrap (resampling frames)."),
        fit_range: str = typer.Option(None, "--fit-range", help="x range X0:X1 of the angle "
                                      "and flux-slope fits (e.g. '4 cm:10 cm'; default: the "
                                      "analysis's, from the impact zone found in the data)."),
        confidence: float = typer.Option(0.95, help="Confidence level of the intervals."),
        model: str = typer.Option(None, help="Model fields (netCDF) to compare with, or "
                                  "'auto' (the moving-front model with the fitted A, B and "
                                  "the measured angles): RMS of q~, h~, mean slope."),
    ):
        """Fit q = -A dh/dx + B, x_f = sqrt(C t), the front exponent and the mean slopes,
        and print them beside the paper's values."""
        from ..analysis.fits import fit_notes
        from ..analysis.pipeline import parse_fit_range
        from ..report.tables import fit_json, fit_table
        from ..workflows import fit_fields, model_rms_line

        fit = fit_fields(fields, output, method=method, confidence=confidence,
                         deming_ratio=deming_ratio, include_feed_zone=include_feed_zone,
                         ci=ci, model=model, fit_range=parse_fit_range(fit_range))
        rms = (model_rms_line(fit["model_rms"], fit["model_rms"]["model"])
               if "model_rms" in fit else None)
        if as_json:  # what -o wrote (with its provenance), else the same without
            typer.echo(output.read_text().rstrip() if output is not None
                       else json.dumps(fit_json(fit), indent=2))
            if rms:
                typer.echo(rms, err=True)
        else:
            typer.echo(fit_table(fit, title=f"heapflow fit {fields}"))
            for line in fit_notes(fit):
                typer.echo(line)
            if rms:
                typer.echo(rms)
