"""``heapflow steady RUNDIR [--window "2 s"]``: the steady-state check of a run's q1 stage,
again, over any window before t = 0 (reads run.h5, writes nothing)."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from ..workflows import steady_check

#: Units of the steady-state record's entries (the rest are flags, counts or lists).
STEADY_UNITS = {"v_mean": "m/s", "v_expected": "m/s", "relative_error": "1",
                "max_segment_error": "1", "window": "s", "tolerance": "1",
                "v_segments": "m/s", "x_range": "m", "v_bins": "m/s", "x_bins": "m",
                "segment_errors": "1", "x_thirds": "m"}


def steady_json(rec: dict) -> dict:
    """The record with every number as {"value", "unit"} (lists keep one unit)."""
    from ..io.jsonable import jsonable
    from ..report.tables import with_units

    out = {}
    for k, v in rec.items():
        if k == "message":
            continue
        unit = STEADY_UNITS.get(k)
        if unit is None or isinstance(v, bool):
            out[k] = jsonable(v)
        elif isinstance(v, list | tuple):
            out[k] = {"value": jsonable(list(v)), "unit": unit}
        else:
            out[k] = with_units(v, unit)
    return out


def register(app: typer.Typer) -> None:
    @app.command("steady")
    def steady_cmd(
        rundir: Path = typer.Argument(..., help="Run directory (with run.h5), or a fields "
                                      "file from 'heapflow analyze' (data from anywhere)."),
        window: str = typer.Option(None, "--window",
                                   help='Check window before t = 0, e.g. "2 s" (bare number: '
                                        "s; default: the run's preparation.steady_window)."),
        tolerance: float = typer.Option(None, "--tolerance",
                                        help="Relative tolerance (default: the run's)."),
        as_json: bool = typer.Option(False, "--json", help="Print the record as JSON "
                                     "(numbers with units) on stdout."),
    ):
        """Check that a run's surface rose uniformly at q1/W before the change (exit status
        0 if steady, 1 if not)."""
        from ..io.rundir import RUN_FILE
        from ..units import parse_option

        if rundir.is_file() and rundir.name != RUN_FILE:  # a fields file
            from ..analysis.steady import steady_from_fields

            rec = steady_from_fields(rundir, parse_option(window, "time", "--window"),
                                     0.1 if tolerance is None else tolerance)
        else:
            rec = steady_check(rundir, parse_option(window, "time", "--window"), tolerance)
        if as_json:
            typer.echo(json.dumps(steady_json(rec)))
            typer.echo(rec["message"], err=True)
        else:
            import textwrap

            segs = ", ".join(f"{v * 1e3:.3g}" for v in rec["v_segments"])
            thirds = (f"rise velocity per third (mm/s, upstream to endwall): {segs} "
                      f"(q1/W = {rec['v_expected'] * 1e3:.3g} mm/s); x range "
                      f"{rec['x_range'][0] * 100:.3g}-{rec['x_range'][1] * 100:.3g} cm")
            for text in (rec["message"], thirds):
                typer.echo(textwrap.fill(text, width=80, subsequent_indent="    "))
        raise typer.Exit(0 if rec["ok"] else 1)
