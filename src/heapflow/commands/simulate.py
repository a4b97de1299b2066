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
        launcher: str = typer.Option(None, "--launcher", help=(
            "MPI launcher template for --engine lammps, e.g. 'srun -n {np}' "
            "(default: '{mpirun} -np {np}' with the environment's mpirun).")),
    ):
        """Simulate the bounded heap: preparation at q1, the feed change at t = 0, the
        relaxation; writes RUNDIR/{config.toml, run.h5, log.txt, checkpoint/}."""
        from ..workflows import simulate

        rundir = simulate(config, output, engine=engine, np=np_ranks, threads=threads,
                          resume=resume, overwrite=overwrite, progress=not quiet,
                          launcher=launcher)
        typer.echo(f"run written to {rundir}")
