"""``heapflow demo``: the main job, end to end.

A reduced-scale feed-rate transition in the DEM (slow-to-fast, 11 -> 35 cm^2/s by default),
then the measurement (fields), the fits (A, B, C, front exponent, mean slopes), the
moving-front model with the fitted constants, the paper's figures, and a table of the
fitted values beside the paper's.

    heapflow demo -o runs/demo                       # packaged slow-to-fast config (W = 0.3 m)
    heapflow demo src/heapflow/data/demo_fast_to_slow.toml -o runs/demo_f2s
    heapflow demo --quick -o runs/demo_quick         # W = 0.1 m: minutes, not paper-like
    heapflow demo CONFIG.toml -o OUT --seeds 5       # ensemble over 5 seeds, as the paper

The packaged configs are copies of ``examples/heap_medium.toml``,
``examples/heap_medium_fast_to_slow.toml`` and (``--quick``) ``examples/heap_small.toml``.

Output folder: ``run_seedN/`` (one run directory each), ``fields.nc`` (measured,
ensemble-averaged), ``model.nc`` (the model on the same grid), ``fit.json``,
``figures/{wedge,transition}.{png,pdf}``.
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

import typer

DEFAULT_CONFIG = "demo_slow_to_fast.toml"
QUICK_CONFIG = "demo_quick.toml"


def packaged_config(name: str = DEFAULT_CONFIG) -> Path:
    """Path of a config shipped inside the package (``heapflow/data``)."""
    return Path(str(resources.files("heapflow") / "data" / name))


def run_demo(config: Path | None, outdir: Path, seeds: int = 1, threads: int | None = None,
             overwrite: bool = False, resume: bool = False, progress: bool = True,
             echo=print) -> dict:
    """Run the whole main job; returns the fit dictionary (also in ``outdir/fit.json``)."""
    from ..analysis.fits import compare_with_model, fit_all, predict_model, print_table
    from ..analysis.pipeline import analyze_runs
    from ..commands.fit import jsonable
    from ..config import read_toml
    from ..errors import ConfigError
    from ..heap import run_heap
    from ..heap.config import heap_config_from_dict
    from ..io.atomic import atomic_write_text
    from ..io.netcdf import write_fields
    from ..report.figures import make_figures

    config = packaged_config() if config is None else Path(config)
    if seeds < 1:
        raise ConfigError("--seeds: must be >= 1")
    data = read_toml(config)
    base = heap_config_from_dict(data, source=str(config))  # validates before any work
    outdir = Path(outdir)
    if outdir.exists() and any(outdir.iterdir()) and not (overwrite or resume):
        raise ConfigError(f"{outdir}: exists and is not empty (use --resume or --overwrite)")
    outdir.mkdir(parents=True, exist_ok=True)

    rundirs = []
    for k in range(seeds):
        cfg = base.model_copy(deep=True)
        cfg.run.seed = base.run.seed + k
        rd = outdir / f"run_seed{cfg.run.seed}"
        echo(f"[1/4] DEM run {k + 1}/{seeds}: seed {cfg.run.seed} -> {rd}")
        run_heap(cfg, rd, progress=progress, resume=resume and rd.exists(),
                 overwrite=overwrite, threads=threads)
        rundirs.append(rd)

    echo("[2/4] measuring fields (surface, flux, slopes, h~, q~, front, mean slope)")
    fields = analyze_runs(rundirs)
    write_fields(fields, outdir / "fields.nc")

    echo("[3/4] fitting A, B, C, front exponent, mean slopes; moving-front model")
    fit = fit_all(fields)
    model = None
    try:
        model = predict_model(fields, fit)
    except Exception as exc:  # the model refuses unphysical fitted constants; say so
        fit["model_error"] = str(exc).splitlines()[0]
        echo(f"      model not run: {fit['model_error']}")
    if model is not None:
        write_fields(model, outdir / "model.nc")
        fit["model_rms"] = compare_with_model(fields, model)
        fit["model_rms"]["model"] = "moving-front (heapflow.model.solve)"
    fit["runs"] = [str(r) for r in rundirs]
    atomic_write_text(outdir / "fit.json", json.dumps(jsonable(fit), indent=2) + "\n")

    echo("[4/4] figures")
    paths = make_figures(fields, outdir / "figures", fit=fit, model=model)
    print_table(fit, title=f"heapflow demo: {config.name}, {seeds} seed(s)")
    if "model_rms" in fit:
        r = fit["model_rms"]
        units = {"q_dev": "m^2/s", "h_dev": "m", "mean_slope": "deg"}
        echo("RMS measured - model: " + ", ".join(
            f"{k} = {r[k]:.3g} {u}" for k, u in units.items() if k in r))
    for p in paths:
        echo(f"wrote {p}")
    echo(f"wrote {outdir / 'fields.nc'}, {outdir / 'fit.json'}")
    return fit


def register(app: typer.Typer) -> None:
    @app.command("demo")
    def demo_cmd(
        config: Path = typer.Argument(
            None, help="Heap run config (TOML); default: the packaged slow-to-fast demo "
            "(heapflow/data/demo_slow_to_fast.toml, W = 0.3 m, ~70 min on 2 cores)."),
        quick: bool = typer.Option(False, "--quick", help="The packaged 10 cm heap instead "
                                   "(a few minutes; checks the chain, not paper-like)."),
        output: Path = typer.Option(Path("runs/demo"), "-o", "--output",
                                    help="Output folder."),
        seeds: int = typer.Option(1, help="Repeated runs with seeds seed, seed+1, ... "
                                  "(the paper averages 5)."),
        threads: int = typer.Option(None, help="Threads for the DEM (default: run.threads)."),
        overwrite: bool = typer.Option(False, "--overwrite", help="Start over in OUTPUT."),
        resume: bool = typer.Option(False, "--resume", help="Continue interrupted runs."),
    ):
        """The main job: a DEM feed-rate transition, measured, fitted, modelled and drawn
        as the paper's figures, with a table beside the paper's values."""
        if quick:
            if config is not None:
                from ..errors import ConfigError

                raise ConfigError("--quick: give either a CONFIG or --quick, not both")
            config = packaged_config(QUICK_CONFIG)
        run_demo(config, output, seeds=seeds, threads=threads, overwrite=overwrite,
                 resume=resume, echo=typer.echo)
