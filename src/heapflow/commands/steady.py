"""``heapflow steady RUNDIR [--window "2 s"]``: the steady-state check of a run's q1 stage,
again, over any window before t = 0 (reads run.h5, writes nothing)."""

from __future__ import annotations

import json
from pathlib import Path

import typer


def steady_check(rundir: Path, window: float | None = None,
                 tolerance: float | None = None) -> dict:
    """:func:`heapflow.heap.steady.steady_state_from_store` on the sampled surface of
    ``RUNDIR/run.h5`` over the last ``window`` seconds (s) before t = 0 (default: the run's
    ``preparation.steady_window``), with ``tolerance`` (default: the run's
    ``preparation.steady_tolerance``). Returns the record plus ``window``, ``tolerance``
    and ``message``."""
    from ..errors import ConfigError
    from ..heap.steady import steady_state_from_store
    from ..io.runstore import open_run, read_run_config, run_file_path

    cfg = read_run_config(rundir)
    prep = cfg.get("preparation", {})
    window = float(prep.get("steady_window", 0.5)) if window is None else float(window)
    tolerance = (float(prep.get("steady_tolerance", 0.1)) if tolerance is None
                 else float(tolerance))
    if window <= 0:
        raise ConfigError(f"--window: must be positive, got {window} s")
    if not 0 < tolerance < 1:
        raise ConfigError(f"--tolerance: must lie between 0 and 1, got {tolerance}")
    with open_run(rundir) as run:
        q1 = float(run.attrs["q1"])
        width = float(run.attrs["width"])
        fzw = float(run.attrs["feed_zone_width"])
    bin_width = cfg.get("sampling", {}).get("surface_bin")
    rec, _, msg = steady_state_from_store(run_file_path(rundir), q1, width, fzw, window,
                                          tolerance, bin_width=bin_width)
    if rec is None:
        raise ConfigError(f"--window: {msg}")
    return dict(rec, window=window, tolerance=tolerance, message=msg)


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
        from ..units import parse_quantity

        w = None if window is None else parse_quantity(window, "time", "--window")
        rec = steady_check(rundir, w, tolerance)
        if as_json:
            typer.echo(json.dumps({k: v for k, v in rec.items() if k != "message"}))
        else:
            typer.echo(rec["message"])
            segs = ", ".join(f"{v * 1e3:.3g}" for v in rec["v_segments"])
            typer.echo(f"segments (mm/s, upstream to endwall): {segs}; x range "
                       f"{rec['x_range'][0] * 100:.3g}-{rec['x_range'][1] * 100:.3g} cm")
        raise typer.Exit(0 if rec["ok"] else 1)
