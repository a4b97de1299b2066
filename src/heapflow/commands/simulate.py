"""``heapflow simulate CONFIG.toml -o RUNDIR``: the bounded-heap DEM run."""

from __future__ import annotations

from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    @app.command("simulate")
    def simulate_cmd(
        config: Path = typer.Argument(..., help="Run configuration (TOML)."),
        output: Path = typer.Option(..., "-o", "--output", help="Run directory to write."),
        resume: bool = typer.Option(False, "--resume",
                                    help="Continue the run in RUNDIR from its checkpoint."),
        overwrite: bool = typer.Option(False, "--overwrite",
                                       help="Replace an existing run directory."),
        threads: int = typer.Option(None, "--threads", help="Engine threads (default: all)."),
        quiet: bool = typer.Option(False, "--quiet", help="No progress bar."),
        engine: str = typer.Option("heapflow", "--engine",
                                   help="heapflow (our engine) or lammps (LAMMPS + MPI)."),
        np_ranks: int = typer.Option(1, "--np", help="MPI ranks for --engine lammps."),
    ):
        """Simulate the bounded heap: preparation at q1, the feed change at t = 0, the
        relaxation; writes RUNDIR/{config.toml, run.h5, log.txt, checkpoint/}."""
        from ..errors import ConfigError
        from ..heap import run_heap

        if resume and overwrite:
            raise ConfigError("--resume and --overwrite exclude each other")
        if engine == "lammps":
            from ..backends.lammps import run_lammps

            rundir = run_lammps(config, output, np=np_ranks, resume=resume,
                                overwrite=overwrite, progress=not quiet)
            typer.echo(f"run written to {rundir}")
            return
        if engine != "heapflow":
            raise ConfigError(f"--engine: {engine!r} is not 'heapflow' or 'lammps'")
        rundir = run_heap(config, output, progress=not quiet, resume=resume,
                          overwrite=overwrite, threads=threads)
        typer.echo(f"run written to {rundir}")
