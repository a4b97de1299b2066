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
        engine: str = typer.Option("heapflow", "--engine", help="heapflow (our CPU engine) or "
                                   "cuda (our GPU engine; NUMBA_ENABLE_CUDASIM=1 runs it in "
                                   "numba's CUDA simulator)."),
        compare_with: str = typer.Option(None, "--compare", help="With --engine cuda: 'cpu' "
                                         "runs the CPU engine on the same input and reports "
                                         "the largest position difference (m)."),
        prep_steps: int = typer.Option(6000, "--prep-steps", help="Untimed steps that compact "
                                       "the bed before the timed run (cached)."),
    ):
        """Dense bed of d = 2 mm +-10% spheres avalanching in a quasi-2D box (12 mm gap),
        the paper's contact parameters, dt = t_c/40: particle-steps per second of this
        engine and, with --lammps, of LAMMPS (gran/hooke/history) on the same particles,
        then where the time goes: our phases (pair, gather, walls, integrate, neighbour,
        other; a second, clocked run of the same steps) beside LAMMPS's timing table."""
        from ..bench import compare
        from ..errors import ConfigError

        if engine not in ("heapflow", "cuda"):
            raise ConfigError(f"--engine: {engine!r} is not 'heapflow' or 'cuda'")
        if compare_with not in (None, "cpu"):
            raise ConfigError(f"--compare: {compare_with!r} is not 'cpu'")
        if compare_with and engine != "cuda":
            raise ConfigError("--compare: only with --engine cuda")
        if engine == "cuda":
            _cuda_bench(n, steps, threads, compare_with == "cpu", prep_steps, as_json, lammps)
            return
        res = compare(n, steps, threads=threads, lammps=lammps, phases=not as_json)
        if as_json:
            out = {k: res[k] for k in ("ours", "lammps", "ratio", "n")}
            out["steps"] = steps
            out["state_digest"] = res["details"][0]["state_digest"]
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


def _cuda_bench(n, steps, threads, compare_cpu, prep_steps, as_json, lammps) -> None:
    """``bench engine --engine cuda``: the GPU engine's throughput on the bench scene."""
    from ..bench import cuda_scene, run_cuda
    from ..dem.cuda_simulation import cuda_available
    from ..errors import ConfigError

    if lammps:
        raise ConfigError("--lammps: not with --engine cuda (compare with --compare cpu)")
    if steps < 1:
        raise ConfigError(f"--steps: must be >= 1, got {steps}")
    ok, why = cuda_available()
    if not ok:
        raise ConfigError(f"--engine cuda: {why}")
    scene = cuda_scene(n, prep_steps=prep_steps)
    res = run_cuda(scene, steps, compare_cpu=compare_cpu, threads=threads)
    if as_json:
        out = {"engine": "cuda", "ours": res["particle_steps_per_s"], "n": res["n"],
               "max_position_difference": res["max_position_difference"],
               "bytes_per_particle": res["bytes_per_particle"], "device": res["device"],
               "units": {"ours": "particle-steps/s", "max_position_difference": "m",
                         "bytes_per_particle": "B"}}  # fmt: skip
        typer.echo(json.dumps(out))
        return
    typer.echo(f"cuda on {res['device']}  n={res['n']}  "
               f"{res['particle_steps_per_s'] / 1e6:8.3f} M particle-steps/s  "
               f"{res['bytes_per_particle']:.0f} B/particle on the device  "
               f"{res['builds']} list builds")
    if res["max_position_difference"] is not None:
        typer.echo(f"largest position difference from the CPU engine after "
                   f"{res['steps'] + 50} steps: {res['max_position_difference']:.3g} m")
