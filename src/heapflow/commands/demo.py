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

from pathlib import Path

import typer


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
        from ..workflows import run_demo

        run_demo(config, output, seeds=seeds, threads=threads, overwrite=overwrite,
                 resume=resume, echo=typer.echo, quick=quick)
