"""``heapflow lammps-deck`` and ``heapflow lammps-check``: the LAMMPS backend's commands.

``heapflow simulate CONFIG --engine lammps -o RUNDIR [--np N]`` (the heap's simulate
command) runs the same scene through :func:`heapflow.backends.lammps.run_lammps`.
"""

from __future__ import annotations

from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    @app.command("lammps-deck")
    def lammps_deck(
        config: Path = typer.Argument(..., help="Heap run config (TOML)."),
        output: Path = typer.Option(..., "-o", "--output", help="Folder for the deck."),
        size_classes: int = typer.Option(
            5, "--size-classes", help="Diameter classes (LAMMPS atom types) for the "
            "per-pair stiffness k_n = m_eff (pi^2 + ln^2 e)/t_c^2."),
        restart_every: str = typer.Option(
            "0.1 s", "--restart-every", help="Simulated time between restart files."),
        dump_every: str = typer.Option(
            None, "--dump-every", help="Simulated time between dumps (default: "
            "sampling.snapshot_interval)."),
        overwrite: bool = typer.Option(False, "--overwrite", help="Replace a non-empty "
                                       "output folder."),
        chunks: bool = typer.Option(False, "--chunks", help="Also write chunks.txt: fix "
                                    "ave/chunk u and phi on the analysis bins per sampling "
                                    "window (heapflow analyze DECK --chunks "
                                    "DECK/chunks.txt)."),
        contacts: bool = typer.Option(False, "--contacts", help="Also write "
                                      "contacts.<step>.local at every dump: the contact "
                                      "list with forces (compute pair/local), for the "
                                      "contact stress of heapflow analyze DECK --cg."),
    ):
        """Write a standalone LAMMPS deck of the heap (in.heap, in.feed, in.resume,
        heap.data) that any LAMMPS with the GRANULAR package runs with no Python:
        ``lmp -in in.heap`` or ``mpirun -np N lmp -in in.heap``."""
        from ..backends.lammps_deck import write_deck
        from ..units import parse_option

        r_every = parse_option(restart_every, "time", "--restart-every")
        d_every = parse_option(dump_every, "time", "--dump-every")
        if r_every <= 0 or (d_every is not None and d_every <= 0):
            from ..errors import ConfigError

            raise ConfigError("--restart-every/--dump-every: must be > 0")
        out = write_deck(config, output, n_classes=size_classes, restart_every=r_every,
                         dump_every=d_every, overwrite=overwrite, chunks=chunks,
                         contacts=contacts)
        typer.echo(f"wrote the LAMMPS deck to {out}; run it there with: lmp -in in.heap "
                   "(or mpirun -np N lmp -in in.heap); continue with: lmp -in in.resume")

    @app.command("lammps-check")
    def lammps_check():
        """Check the LAMMPS installation (module, MPI, GRANULAR) and the contact mapping
        on one binary collision (e and t_c as configured)."""
        from ..workflows import lammps_check as check

        info = check()
        res = info["collision"]
        typer.echo(f"LAMMPS {info['version']}: GRANULAR {'yes' if info['granular'] else 'no'}"
                   f", MPI {'yes' if info['mpi'] else 'no'} ({info['mpi_library']})")
        typer.echo(f"lmp: {info['lmp']}; mpirun: {info['mpirun']}")
        typer.echo(f"binary collision, d = 2 mm, t_c = 1e-4 s, e = 0.8, dt = t_c/40: "
                   f"e = {res['e']:.4f}, t_c = {res['t_c']:.4e} s")
