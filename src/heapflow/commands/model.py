"""``heapflow model``: run a continuum model of the transition.

    heapflow model CONFIG.toml [-o OUT.nc] [--json] [--plot FIG.png]
    heapflow model --q1 "11 cm^2/s" --q2 "35 cm^2/s" --width "0.69 m" --alpha1 27.9 \
        --alpha-w 29.7 --A "0.028 m^2/s" [--B -0.015] [--times 0.25,0.75,2.0] [--nx 138] \
        [--variant moving-front|fickian|nonlinear] -o OUT.nc [--json] [--plot FIG.png]

Flags override the config file. Everything is validated before anything is computed or
written; errors are one line (exit status 2) and leave no file behind.
"""

from __future__ import annotations

from pathlib import Path

import typer


def _merge_flags(data: dict, flags: dict) -> dict:
    """Put command-line values (strings with optional units) into the config dict."""
    geometry = dict(data.get("geometry", {}))
    feed = dict(data.get("feed", {}))
    model = dict(data.get("model", {}))
    if flags["width"] is not None:
        geometry["width"] = flags["width"]
    if flags["q1"] is not None or flags["q2"] is not None:
        if feed.get("kind", "step") != "step":
            feed = {}
        feed["kind"] = "step"
        for k in ("q1", "q2"):
            if flags[k] is not None:
                feed[k] = flags[k]
    for key in ("alpha1", "alpha_w", "A", "B", "nx", "variant"):
        if flags[key] is not None:
            model[key] = flags[key]
    if flags["times"] is not None:
        model["times"] = [s.strip() for s in flags["times"].split(",") if s.strip()]
    if flags["fit_beyond_feed_zone"]:
        model["slope_fit"] = "beyond-feed-zone"
    out = dict(data)
    if geometry:
        out["geometry"] = geometry
    if feed:
        out["feed"] = feed
    out["model"] = model
    return out


def _summary(ds) -> dict:
    import math

    def num(v):
        v = float(v)
        return v if math.isfinite(v) else None

    return {
        "C": num(ds.attrs.get("C", float("nan"))),
        "t_wall": num(ds.attrs.get("t_wall", float("nan"))),
        "final_mean_slope": num(ds.mean_slope.values[-1]),
    }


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
        alpha1: str | None = typer.Option(None, "--alpha1", help="Mean angle at q1 (deg)."),
        alpha_w: str | None = typer.Option(None, "--alpha-w", help="Wedge angle (deg)."),
        a: str | None = typer.Option(None, "--A", help="A of q = -A dh/dx + B (m^2/s)."),
        b: str | None = typer.Option(None, "--B", help="B of q = -A dh/dx + B (m^2/s)."),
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
            False, "--json", help="Print {C, t_wall, final_mean_slope} as JSON on stdout."
        ),
        plot: Path | None = typer.Option(None, "--plot", help="Fig. 3-style PNG to write."),
    ):
        """Run a continuum model of a feed-rate transition (wedge / moving-front diffusion,
        Fickian, nonlinear) and write netCDF, JSON and a Fig. 3-style figure."""
        import json

        from ..config import read_toml, validate
        from ..errors import ConfigError
        from ..model.config import ModelRunConfig, run_config

        data = read_toml(config) if config is not None else {}
        heap_sections = {"particles", "contact", "run", "preparation", "sampling",
                         "static_bed", "feeder"}
        if config is not None and heap_sections & set(data):
            # a DEM run config (heapflow simulate) serves the model too: validate it as
            # one, then keep the sections the model reads
            from ..heap.config import HeapRunConfig

            validate(HeapRunConfig, data, source=str(config))
            data = {k: v for k, v in data.items() if k not in heap_sections}
        flags = dict(q1=q1, q2=q2, width=width, alpha1=alpha1, alpha_w=alpha_w, A=a, B=b,
                     times=times, nx=nx, variant=variant,
                     fit_beyond_feed_zone=fit_beyond_feed_zone)
        data = _merge_flags(data, flags)
        if "feed" not in data:
            raise ConfigError("feed: give a config file with [feed] or --q1 and --q2")
        source = str(config) if config is not None else "command line"
        cfg = validate(ModelRunConfig, data, source=source)
        for path, suffix in ((output, ".nc"), (plot, ".png")):
            if path is not None and path.suffix.lower() != suffix:
                raise ConfigError(f"{path}: expected a {suffix} file name")
        ds = run_config(cfg, base_dir=config.parent if config is not None else None)

        png = None
        if plot is not None:
            from ..report.model_figures import figure_png_bytes

            png = figure_png_bytes(ds)
        if output is not None:
            from ..io.netcdf import write_fields

            write_fields(ds, output)
        if png is not None:
            from ..io.atomic import atomic_write_bytes

            atomic_write_bytes(plot, png)
        summary = _summary(ds)
        if json_out:
            typer.echo(json.dumps(summary))
        else:
            parts = [f"variant {ds.attrs['variant']}"]
            if summary["C"] is not None:
                parts.append(f"C = {summary['C']:.5g} m^2/s, t_wall = {summary['t_wall']:.4g} s")
            parts.append(f"final mean slope = {summary['final_mean_slope']:.4g} deg")
            for p in (output, plot):
                if p is not None:
                    parts.append(f"wrote {p}")
            typer.echo("; ".join(parts), err=True)
