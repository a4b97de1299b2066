"""``heapflow bench engine``: time the DEM engine (and LAMMPS) on this machine."""

from __future__ import annotations

import json

import typer


def register(app: typer.Typer) -> None:
    bench = typer.Typer(help="Benchmarks of this machine.", no_args_is_help=True)
    app.add_typer(bench, name="bench")

    @bench.command("engine")
    def engine_cmd(
        n: int = typer.Option(5000, "--n", help="Number of particles."),
        steps: int = typer.Option(1000, "--steps", help="Timed steps."),
        threads: int = typer.Option(1, "--threads", help="Threads (ours) and MPI ranks (LAMMPS)."),
        lammps: bool = typer.Option(False, "--lammps", help="Also run LAMMPS on the same bed."),
        as_json: bool = typer.Option(False, "--json", help="Print one JSON object on stdout."),
    ):
        """Dense bed of d = 2 mm +-10% spheres avalanching in a quasi-2D box (12 mm gap),
        the paper's contact parameters, dt = t_c/40: particle-steps per second of this
        engine and, with --lammps, of LAMMPS (gran/hooke/history) on the same particles,
        then where the time goes: our phases (pair, gather, walls, integrate, neighbour,
        other; a second, clocked run of the same steps) beside LAMMPS's timing table."""
        from ..bench import compare

        res = compare(n, steps, threads=threads, lammps=lammps, phases=not as_json)
        if as_json:
            out = {k: res[k] for k in ("ours", "lammps", "ratio", "n")}
            typer.echo(json.dumps(out))
            return
        for d in res["details"]:
            typer.echo(
                f"{d['code']:9s} {d['workers']} worker(s)  n={d['n']}  "
                f"{d['particle_steps_per_s'] / 1e6:8.3f} M particle-steps/s  "
                f"peak RSS {d.get('peak_rss_mb', float('nan')):.0f} MB"
            )
        if res["ratio"] is not None:
            typer.echo(f"ratio ours/LAMMPS: {res['ratio']:.2f}")
        from ..bench import format_phases

        for line in format_phases(res["details"]):
            typer.echo(line)
