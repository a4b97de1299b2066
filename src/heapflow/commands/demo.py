"""``heapflow demo``: the main job, end to end, or (``--quick``) the paper's science from a
shipped DEM run in about a minute.

    heapflow demo --quick                            # shipped 30 cm run + live tiny-heap check
    heapflow demo -o runs/demo                       # packaged slow-to-fast config (W = 0.3 m)
    heapflow demo src/heapflow/data/demo_fast_to_slow.toml -o runs/demo_f2s
    heapflow demo CONFIG.toml -o OUT --seeds 5       # ensemble over 5 seeds, as the paper
    heapflow demo --dry-run                          # the plan and the time estimate only

The full job: a reduced-scale feed-rate transition in the DEM (slow-to-fast, 11 -> 35
cm^2/s by default), then the measurement (fields), the fits (A, B, C, front exponent,
mean slopes), the moving-front model with the fitted constants, the paper's figures, and
a table of the fitted values beside the paper's. The packaged configs are copies of
``examples/heap_medium.toml`` and ``examples/heap_medium_fast_to_slow.toml``.

``--quick``: a live DEM check of a 4 cm heap (the engine runs on this machine), then the
same measurement, fits, model and figures on the shipped sampled fields of a real 30 cm
run (``heapflow/data/heap_medium``, made by ``heapflow simulate
examples/heap_medium.toml``).

Output folder: ``run_seedN/`` (one run directory each; ``--quick``: ``live_check/``),
``fields.nc`` (measured, ensemble-averaged), ``model.nc`` (the model on the same grid),
``fit.json``, ``figures/{wedge,transition}.{png,pdf}``.
"""

from __future__ import annotations

from pathlib import Path

import typer

from . import THREADS_HELP, exit_status_epilog


def register(app: typer.Typer) -> None:
    @app.command("demo", epilog=exit_status_epilog())
    def demo_cmd(
        config: Path = typer.Argument(
            None, help="Heap run config (TOML); default: the packaged slow-to-fast demo "
            "(heapflow/data/demo_slow_to_fast.toml, W = 0.3 m; see README.md for its time)."),
        quick: bool = typer.Option(False, "--quick", help="Analyse the shipped 30 cm DEM "
                                   "run and run a live check of a tiny heap instead (about "
                                   "a minute; README.md has the measured time)."),
        case: str = typer.Option(None, "--case", help="With --quick: the shipped run to "
                                 "analyse, medium (W = 0.30 m, the default) or paper (the "
                                 "paper's W = 0.69 m case)."),
        output: Path = typer.Option(None, "-o", "--output", help="Output folder (default: "
                                    "runs/demo, with --quick runs/demo_quick)."),
        seeds: int = typer.Option(1, "--seeds", help="Repeated runs with seeds seed, "
                                  "seed+1, ... (the paper averages 5)."),
        threads: int = typer.Option(None, "--threads", help=THREADS_HELP),
        overwrite: bool = typer.Option(False, "--overwrite", help="Start over in OUTPUT."),
        resume: bool = typer.Option(False, "--resume", help="Continue interrupted runs in "
                                    "OUTPUT (which must exist)."),
        dry_run: bool = typer.Option(False, "--dry-run", help="Print the plan (stages, "
                                     "particles, estimated time from a short calibration) "
                                     "and exit."),
        quiet: bool = typer.Option(False, "--quiet", help="No progress bar."),
    ):
        """The main job: a DEM feed-rate transition, measured, fitted, modelled and drawn
        as the paper's figures, with a table beside the paper's values (--quick: the same
        on a shipped 30 cm run, plus a live check of the engine)."""
        from ..workflows import dry_run as plan
        from ..workflows import run_demo

        if dry_run:
            for line in plan(config, quick=quick, seeds=seeds, threads=threads,
                             case=case or "medium"):
                typer.echo(line)
            return
        if output is None:
            output = Path("runs/demo_quick" if quick else "runs/demo")
        run_demo(config, output, seeds=seeds, threads=threads, overwrite=overwrite,
                 resume=resume, echo=typer.echo, quick=quick, progress=not quiet,
                 case=case)
