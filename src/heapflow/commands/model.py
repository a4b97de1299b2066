"""``heapflow model``: run a continuum model of the transition.

    heapflow model CONFIG.toml [-o OUT.nc] [--json] [--plot FIG.png]
    heapflow model --q1 "11 cm^2/s" --q2 "35 cm^2/s" --width "0.69 m" --alpha-1 27.9 \
        --alpha-w 29.7 --flux-slope-a "0.028 m^2/s" [--flux-slope-b -0.015] \
        [--times 0.25,0.75,2.0] [--nx 138] [--variant moving-front|fickian|nonlinear] \
        -o OUT.nc [--json] [--plot FIG.png]

Flags override the config file; the old spellings --alpha1, --A and --B still work
(hidden). Everything is validated before anything is computed or written; errors are one
line (exit status 2) and leave no file behind. A width, gap or feed rate outside the
plausible range of a lab heap is a warning (a bare number is in SI units).
"""

from __future__ import annotations

from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    @app.command("model")
    def model_cmd(
        config: Path | None = typer.Argument(
            None, help="TOML file with the sections geometry, feed and model (see docs/models.md)."
        ),
        q1: str | None = typer.Option(None, "--q1", help="Feed rate before the change, "
                                      "e.g. '11 cm^2/s' (bare number: m^2/s)."),
        q2: str | None = typer.Option(None, "--q2", help="Feed rate after the change."),
        width: str | None = typer.Option(None, "--width", help="Heap width W, e.g. '0.69 m'."),
        alpha_1: str | None = typer.Option(None, "--alpha-1", help="Mean angle at q1 "
                                           "(deg)."),
        alpha_w: str | None = typer.Option(None, "--alpha-w", help="Wedge angle (deg)."),
        a: str | None = typer.Option(None, "--flux-slope-a", help="A of q = -A dh/dx + B "
                                     "(m^2/s)."),
        b: str | None = typer.Option(None, "--flux-slope-b", help="B of q = -A dh/dx + B "
                                     "(m^2/s)."),
        old_alpha1: str | None = typer.Option(None, "--alpha1", hidden=True),
        old_a: str | None = typer.Option(None, "--A", hidden=True),
        old_b: str | None = typer.Option(None, "--B", hidden=True),
        times: str | None = typer.Option(
            None, "--times", help="Output times, comma-separated (s), e.g. 0.25,0.75,2.0."
        ),
        nx: int | None = typer.Option(None, "--nx", help="Number of output bins."),
        variant: str | None = typer.Option(
            None, "--variant", help="moving-front (default), fickian or nonlinear."
        ),
        fit_beyond_feed_zone: bool = typer.Option(
            False, "--fit-beyond-feed-zone",
            help="Fit the mean slope only beyond the feed zone.",
        ),
        output: Path | None = typer.Option(None, "-o", "--output", help="netCDF file to write."),
        json_out: bool = typer.Option(
            False, "--json", help="Print {C, t_wall, final_mean_slope}, each {value, unit}, "
            "as JSON on stdout (the human summary goes to stderr)."
        ),
        plot: Path | None = typer.Option(None, "--plot", help="Fig. 3-style PNG to write."),
    ):
        """Run a continuum model of a feed-rate transition (wedge / moving-front diffusion,
        Fickian, nonlinear) and write netCDF, JSON and a Fig. 3-style figure."""
        import json

        from ..report.tables import with_units
        from ..workflows import run_model
        from . import hidden_alias

        overrides = dict(
            q1=q1, q2=q2, width=width, alpha_w=alpha_w, nx=nx, variant=variant,
            alpha1=hidden_alias("--alpha-1", old_alpha1, alpha_1),
            A=hidden_alias("--flux-slope-a", old_a, a), B=hidden_alias("--flux-slope-b", old_b, b),
            fit_beyond_feed_zone=fit_beyond_feed_zone,
            times=None if times is None else [s.strip() for s in times.split(",")
                                              if s.strip()])
        res = run_model(config, overrides, output=output, plot=plot)
        summary = res.summary
        parts = [f"variant {res.dataset.attrs['variant']}"]
        if summary["C"] is not None:
            parts.append(f"C = {summary['C']:.5g} m^2/s, t_wall = {summary['t_wall']:.4g} s")
        parts.append(f"final mean slope = {summary['final_mean_slope']:.4g} deg")
        for p in (output, plot):
            if p is not None:
                parts.append(f"wrote {p}")
        if json_out:
            units = {"C": "m^2/s", "t_wall": "s", "final_mean_slope": "deg"}
            typer.echo(json.dumps({k: with_units(v, units[k]) for k, v in summary.items()}))
            typer.echo("; ".join(parts), err=True)
        else:
            typer.echo("; ".join(parts))
