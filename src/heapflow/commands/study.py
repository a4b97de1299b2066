"""``heapflow study STUDY.toml -o DIR``: the paper's study as one resumable command, and
``heapflow branch SOURCE CONFIG -o RUNDIR``: a run continued from another run's
checkpoint at the feed change with another feed schedule (what the study's branches are).
"""

from __future__ import annotations

import json
from pathlib import Path

import typer

from . import THREADS_HELP, exit_status_epilog


def register(app: typer.Typer) -> None:
    @app.command("study", epilog=exit_status_epilog())
    def study_cmd(
        study: Path = typer.Argument(..., help="The study (TOML; examples/study_*.toml)."),
        output: Path = typer.Option(None, "-o", "--output", help="Study folder: runs/, "
                                    "configs/, logs/, analysis/, study.json, study.nc "
                                    "(required unless --dry-run)."),
        scheduler: str = typer.Option("local", "--scheduler", help="local (a Dask "
                                      "LocalCluster here), dask (a running scheduler, "
                                      "--address), slurm or pbs (dask-jobqueue)."),
        address: str = typer.Option(None, "--address", help="Scheduler address for "
                                    "--scheduler dask (tcp://host:8786)."),
        workers: int = typer.Option(None, "--workers", help="Runs at once (local: "
                                    "workers; slurm/pbs: jobs); default: cores / threads."),
        threads: int = typer.Option(None, "--threads", help=THREADS_HELP.replace(
            "the config's run.threads, else all cores", "STUDY.toml's resources.threads")
            + " Per run."),
        sbatch: Path = typer.Option(None, "--sbatch", help="Write sbatch job arrays (and "
                                    "a submit script) into this folder instead of "
                                    "running; then run the study again to analyse."),
        dry_run: bool = typer.Option(False, "--dry-run", help="Print the runs, their "
                                     "order, simulated seconds, the saving from "
                                     "branching and a cost estimate, and exit."),
        as_json: bool = typer.Option(False, "--json", help="Print the results as one JSON "
                                     "object on stdout (numbers with units)."),
    ):
        """Steady flows and every single transition among the feed rates, for every seed,
        branched from shared preparations, on Dask; pooled into the flux-slope collapse and
        a per-transition table against the moving-front model."""
        import sys

        from ..errors import ConfigError
        from ..study import load_study, plan_study

        cfg = load_study(study)
        if threads is not None:
            if threads < 1:
                raise ConfigError("--threads: must be >= 1")
            cfg.resources.threads = threads
        if workers is not None and workers < 1:
            raise ConfigError("--workers: must be >= 1")

        def echo(line: str) -> None:
            print(line, file=sys.stderr if as_json else sys.stdout, flush=True)

        if dry_run:
            from ..study.execute import default_workers
            from ..study.plan import plan_lines
            from ..workflows import calibrate, calibration_size, plan_run

            plan = plan_study(cfg)
            import os

            from ..heap.config import heap_config_from_dict

            biggest = max(plan.runs, key=lambda r: r.particle_steps)
            size = calibration_size(plan_run(heap_config_from_dict(biggest.config)))
            # calibrated with the threads a run gets, or all this machine's cores if fewer
            used = min(cfg.resources.threads, os.cpu_count() or 1)
            rate = calibrate(used, n=size)
            n = workers or default_workers(cfg.resources.threads)
            for line in plan_lines(plan, rate, n):
                echo(line)
            if used < cfg.resources.threads:
                echo(f"  (the rate is of {used} thread(s): this machine has {used} core(s), "
                     f"a run is given {cfg.resources.threads})")
            return
        if output is None:
            raise ConfigError("-o/--output: the study folder is required")
        if sbatch is not None:
            from ..study.sbatch import write_sbatch

            for p in write_sbatch(plan_study(cfg), output, sbatch):
                echo(f"wrote {p}")
            return
        from ..study import run_study

        result = run_study(cfg, output, scheduler=scheduler, workers=workers,
                           address=address, echo=echo)
        if as_json:
            from ..study.analysis import study_json

            typer.echo(json.dumps(study_json(result), indent=2))

    @app.command("branch", epilog=exit_status_epilog())
    def branch_cmd(
        source: Path = typer.Argument(..., help="Run directory to branch from (it holds a "
                                      "checkpoint at the feed change, t = 0)."),
        config: Path = typer.Argument(..., help="The branch's run config (TOML): the "
                                      "source's, with another feed after t = 0 and/or "
                                      "run.duration."),
        output: Path = typer.Option(..., "-o", "--output", help="New run directory."),
        resume: bool = typer.Option(False, "--resume", help="Continue an interrupted "
                                    "branch in OUTPUT."),
        overwrite: bool = typer.Option(False, "--overwrite", help="Replace OUTPUT."),
        threads: int = typer.Option(None, "--threads", help=THREADS_HELP),
        quiet: bool = typer.Option(False, "--quiet", help="No progress bar."),
    ):
        """Continue SOURCE from its checkpoint at the feed change with CONFIG's feed
        schedule into a new ordinary run directory (bit for bit the run CONFIG gives
        from the start; recorded in its run.h5 as branched_from)."""
        from ..heap.run import branch_run

        rundir = branch_run(source, config, output, progress=not quiet, resume=resume,
                            overwrite=overwrite, threads=threads)
        typer.echo(f"run written to {rundir}")

    @app.command("study-task", hidden=True)
    def study_task_cmd(
        folder: Path = typer.Argument(..., help="Study folder (with plan.json)."),
        kind: str = typer.Option(..., "--kind", help="prepare | branch"),
        index: int = typer.Option(..., "--index", help="Index among the runs of KIND."),
    ):
        """One run of a study's plan.json (the task of an sbatch job array)."""
        from ..study.execute import execute_run

        runs = json.loads((folder / "plan.json").read_text())["runs"]
        mine = [r for r in runs if (r["kind"] == "prepare") == (kind == "prepare")]
        res = execute_run(mine[index])
        typer.echo(f"{res['name']}: done in {res['wall_s']:.1f} s")
