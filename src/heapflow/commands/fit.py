"""``heapflow fit fields.nc [--json]``: A, B, C, front exponent, mean slopes."""

from __future__ import annotations

import json
import math
from pathlib import Path

import typer


def jsonable(obj):
    """NaN and inf become null, numpy scalars floats: strict JSON."""
    if isinstance(obj, dict):
        return {k: jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    if hasattr(obj, "item") and not isinstance(obj, str):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def register(app: typer.Typer) -> None:
    @app.command("fit")
    def fit_cmd(
        fields: Path = typer.Argument(..., help="Fields file from 'heapflow analyze'."),
        as_json: bool = typer.Option(False, "--json", help="Print JSON instead of a table."),
        output: Path = typer.Option(None, "-o", "--output", help="Also write the JSON here."),
        method: str = typer.Option("deming", help="Flux-slope fit reported as A, B: deming "
                                   "| ols_q_on_slope | ols_slope_on_q (all are computed)."),
        include_feed_zone: bool = typer.Option(False, "--include-feed-zone",
                                               help="Use the feed zone in the flux-slope fit."),
        deming_ratio: float = typer.Option(None, help="Error-variance ratio var(q)/var(dh/dx) "
                                           "((m^2/s)^2); default: from frame-to-frame noise."),
        ci: str = typer.Option("formal", help="formal | bootstrap (resampling frames)."),
        confidence: float = typer.Option(0.95, help="Confidence level of the intervals."),
        model: str = typer.Option(None, help="Model fields (netCDF) to compare with, or "
                                  "'auto' (the moving-front model with the fitted A, B and "
                                  "the measured angles): RMS of q~, h~, mean slope."),
    ):
        """Fit q = -A dh/dx + B, x_f = sqrt(C t), the front exponent and the mean slopes,
        and print them beside the paper's values."""
        from ..analysis.fits import compare_with_model, fit_all, print_table
        from ..io.atomic import atomic_write_text
        from ..io.netcdf import read_fields

        ds = read_fields(fields, required=("surface_height", "h_dev", "x_front",
                                           "mean_slope"))
        fit = fit_all(ds, confidence=confidence, method=method, deming_ratio=deming_ratio,
                      include_feed_zone=include_feed_zone, ci=ci)
        if model == "auto":
            from ..analysis.fits import predict_model

            fit["model_rms"] = compare_with_model(ds, predict_model(ds, fit))
            fit["model_rms"]["model"] = "moving-front (heapflow.model.solve)"
        elif model is not None:
            fit["model_rms"] = compare_with_model(ds, read_fields(Path(model)))
            fit["model_rms"]["model"] = str(model)
        text = json.dumps(jsonable(fit), indent=2)
        if output is not None:
            atomic_write_text(output, text + "\n")
        if as_json:
            typer.echo(text)
        else:
            print_table(fit, title=f"heapflow fit {fields}")
            if "model_rms" in fit:
                r = fit["model_rms"]
                units = {"q_dev": "m^2/s", "h_dev": "m", "mean_slope": "deg"}
                typer.echo(f"RMS measured - model ({r['model']}): " + ", ".join(
                    f"{k} = {r[k]:.3g} {u}" for k, u in units.items() if k in r))
