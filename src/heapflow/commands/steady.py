"""``heapflow steady RUNDIR [--window "2 s"]``: the steady-state check of a run's q1 stage,
again, over any window before t = 0 (reads run.h5, writes nothing)."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from ..workflows import steady_check


def register(app: typer.Typer) -> None:
    @app.command("steady")
    def steady_cmd(
        rundir: Path = typer.Argument(..., help="Run directory (with run.h5)."),
        window: str = typer.Option(None, "--window",
                                   help='Check window before t = 0, e.g. "2 s" (bare number: '
                                        "s; default: the run's preparation.steady_window)."),
        tolerance: float = typer.Option(None, "--tolerance",
                                        help="Relative tolerance (default: the run's)."),
        as_json: bool = typer.Option(False, "--json", help="Print the record as JSON."),
    ):
        """Check that a run's surface rose uniformly at q1/W before the change (exit status
        0 if steady, 1 if not)."""
        from ..units import parse_option

        rec = steady_check(rundir, parse_option(window, "time", "--window"), tolerance)
        if as_json:
            typer.echo(json.dumps({k: v for k, v in rec.items() if k != "message"}))
        else:
            typer.echo(rec["message"])
            segs = ", ".join(f"{v * 1e3:.3g}" for v in rec["v_segments"])
            typer.echo(f"segments (mm/s, upstream to endwall): {segs}; x range "
                       f"{rec['x_range'][0] * 100:.3g}-{rec['x_range'][1] * 100:.3g} cm")
        raise typer.Exit(0 if rec["ok"] else 1)
