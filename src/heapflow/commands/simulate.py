"""``heapflow simulate CONFIG.toml -o RUNDIR``: the bounded-heap DEM run
(``--dry-run``: its plan and estimated time only)."""

from __future__ import annotations

from pathlib import Path

import typer

from . import THREADS_HELP, exit_status_epilog


def register(app: typer.Typer) -> None:
    @app.command("simulate", epilog=exit_status_epilog())
    def simulate_cmd(
        config: Path = typer.Argument(..., help="Run configuration (TOML)."),
        output: Path = typer.Option(None, "-o", "--output", help="Run directory to write "
                                    "(required unless --dry-run)."),
        resume: bool = typer.Option(False, "--resume", help="Continue the run in OUTPUT "
                                    "(which must exist) from its checkpoint."),
        overwrite: bool = typer.Option(False, "--overwrite",
                                       help="Replace an existing run directory."),
        threads: int = typer.Option(None, "--threads", help=THREADS_HELP),
        quiet: bool = typer.Option(False, "--quiet", help="No progress bar."),
        engine: str = typer.Option("heapflow", "--engine",
                                   help="heapflow (our engine on the CPU), cuda (our engine "
                                   "on a CUDA GPU; needs heapflow[cuda]) or lammps (LAMMPS "
                                   "+ MPI)."),
        np_ranks: int = typer.Option(1, "--np", help="MPI ranks for --engine lammps."),
        launcher: str = typer.Option(None, "--launcher", help=(
            "MPI launcher template for --engine lammps, e.g. 'srun -n {np}' "
            "(default: '{mpirun} -np {np}' with the environment's mpirun).")),
        dry_run: bool = typer.Option(False, "--dry-run", help="Print the plan (stages, "
                                     "particles, estimated time from a short calibration "
                                     "of our engine) and exit."),
    ):
        """Simulate the bounded heap: preparation at q1, the feed change at t = 0, the
        relaxation; writes RUNDIR/{config.toml, run.h5, log.txt, checkpoint/}."""
        from ..errors import ConfigError
        from ..workflows import dry_run as plan
        from ..workflows import simulate

        if dry_run:
            for line in plan(config, threads=threads):
                typer.echo(line)
            return
        if output is None:
            raise ConfigError("-o/--output: the run directory to write is required")
        rundir = simulate(config, output, engine=engine, np=np_ranks, threads=threads,
                          resume=resume, overwrite=overwrite, progress=not quiet,
                          launcher=launcher)
        typer.echo(f"run written to {rundir}")
        from ..errors import DataFileError
        from ..heap.health import run_health_notes
        from ..io.runstore import open_run

        try:
            with open_run(rundir) as run:
                attrs = run.attrs
        except DataFileError:
            attrs = {}  # a run directory whose run.h5 holds nothing to read yet, say
        for line in run_health_notes(attrs):
            typer.echo(f"heapflow: {line}", err=True)
