"""``heapflow analyze RUNDIR... -o fields.nc``: measured fields of one or more runs."""

from __future__ import annotations

from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    @app.command("analyze")
    def analyze_cmd(
        rundirs: list[Path] = typer.Argument(..., help="Run directories, LAMMPS dump files, "
                                             "globs or folders of dumps (any names; frames "
                                             "ordered by their TIME/TIMESTEP); several "
                                             "runs: the ensemble average."),
        output: Path = typer.Option(..., "-o", "--output", help="netCDF file to write."),
        source: str = typer.Option("auto", help="auto | fields | snapshots | dumps"),
        window: float = typer.Option(0.05, help="Averaging window for snapshots and dumps "
                                     "(s)."),
        dump: list[Path] = typer.Option(None, "--dump", help="LAMMPS dump file(s) to read "
                                        "(default: *.dump, dump.*, *.lammpstrj in RUNDIR)."),
        dt: str = typer.Option(None, help="LAMMPS time step, for dumps without ITEM: TIME "
                               "(e.g. '2.5e-6 s')."),
        units: str = typer.Option(None, "--units", help="LAMMPS unit style of dumps without "
                                  "ITEM: UNITS: si (default), cgs, micro, nano, metal, real."),
        feed_side: str = typer.Option("auto", "--feed-side", help="Wall the dumps' heap is "
                                      "fed at: auto (from the data), left (x = 0), right "
                                      "(x = W: mirrored)."),
        t_change: str = typer.Option(None, "--t-change", help="Time of the feed change on "
                                     "the run's clock (default: run.h5 attribute, else 0)."),
        q1: str = typer.Option(None, help="Feed rate before the change (e.g. '11 cm^2/s'); "
                               "default: run.h5 attributes, then RUNDIR/config.toml \\[feed]."),
        q2: str = typer.Option(None, help="Feed rate after the change."),
        width: str = typer.Option(None, help="Heap width W (default: run.h5 / config)."),
        gap: str = typer.Option(None, help="Gap T (default: run.h5 / config)."),
        diameter: str = typer.Option(None, help="Particle diameter d (front threshold d/2)."),
        feed_zone_width: str = typer.Option(None, "--feed-zone-width",
                                            help="Feed zone width (excluded from fits)."),
        phi_bar: str = typer.Option("measured", "--phi-bar", help="'measured' (mean "
                                    "packing fraction below the surface) or a number."),
        rates: str = typer.Option("bulk", help="q1, q2 of h~ and q~: 'bulk' (the feed rates "
                                  "times phi_bar_nominal / phi_bar: what the heap receives) "
                                  "or 'nominal' (as configured)."),
        surface: str = typer.Option("packing", help="Definition of h: 'packing' (phi "
                                    "falls to phi_bulk/2) or 'optical' (the projected "
                                    "surface seen through the front wall; needs particles)."),
        cg: str = typer.Option(None, "--cg", help="Coarse-grained fields instead of bins: "
                               "'gauss' or 'lucy' kernel (docs/measurement.md)."),
        cg_width: str = typer.Option(None, "--cg-width", help="Kernel width w of --cg (e.g. "
                                     "'2 mm'; default the particle diameter d)."),
        feed_delay: str = typer.Option(None, "--feed-delay", help="Time from the feed "
                                       "change to its arrival on the heap (default: from "
                                       "the run's config, else 0 with a note)."),
        reference_window: str = typer.Option("0.5 s", "--reference-window", help="The "
                                             "reference h(x, 0) is the mean surface over "
                                             "this window before t = 0 (>= 3 frames)."),
        fit_range: str = typer.Option(None, "--fit-range", help="x range X0:X1 of the angle "
                                      "and flux-slope fits (e.g. '4 cm:10 cm'; default: "
                                      "from the impact zone found in the data to W)."),
        chunks: Path = typer.Option(None, "--chunks", help="LAMMPS fix ave/chunk file "
                                    "(compute chunk/atom bin/2d in x and z, units box): "
                                    "time-averaged u and phi from it, the surface from "
                                    "the dumps."),
        chunk_ave: str = typer.Option("one", "--chunk-ave", help="The fix's ave setting: "
                                      "one, running or window:M (undone to per-block "
                                      "values)."),
        chunk_norm: str = typer.Option("all", "--chunk-norm", help="The fix's norm "
                                       "setting: all, sample or none."),
        contacts: list[Path] = typer.Option(None, "--contacts", help="With --cg on LAMMPS "
                                            "dumps: dump local contact file(s), a folder "
                                            "or a glob (compute property/local patom1 "
                                            "patom2 + pair/local fx fy fz [p1 p2 p3]); "
                                            "default: the dump local files beside the "
                                            "dumps."),
        contact_columns: str = typer.Option(None, "--contact-columns", help="What the "
                                            "contact file's columns after 'index' hold: "
                                            "id1,id2,fx,fy,fz[,ftx,fty,ftz] or skip "
                                            "(default: by their count, 5 or 8)."),
        quiet: bool = typer.Option(False, "--quiet", help="No progress bar."),
        old_progress: bool = typer.Option(False, "--progress", hidden=True),
    ):
        """Surface height, velocity, packing fraction, flux, slopes, h~, q~, front, mean
        slope of RUNDIR(s) -> a netCDF fields file."""
        from ..analysis.pipeline import analysis_notes, parse_fit_range
        from ..errors import HeapflowError
        from ..units import parse_option
        from ..workflows import measure_runs

        if phi_bar != "measured":
            try:
                pb: float | str = float(phi_bar)
            except ValueError:
                raise HeapflowError(f"--phi-bar: 'measured' or a number, got {phi_bar!r}") \
                    from None
        else:
            pb = "measured"
        if chunks is not None and cg:
            raise HeapflowError("--chunks: not with --cg (the chunk file holds binned fields)")
        cg_options = _cg_options(cg, contacts, contact_columns)
        _warn_implausible(width, gap, diameter, q1, q2)
        ds = measure_runs(
            rundirs, output, source=source, window=window, dumps=dump or None,
            dt=parse_option(dt, "time", "--dt"), phi_bar=pb, progress=not quiet, rates=rates,
            surface=surface, **({"units": units} if units else {}),
            **({"feed_side": feed_side} if feed_side != "auto" else {}),
            q1=parse_option(q1, "flux", "--q1"), q2=parse_option(q2, "flux", "--q2"),
            width=parse_option(width, "length", "--width"),
            gap=parse_option(gap, "length", "--gap"),
            diameter=parse_option(diameter, "length", "--diameter"),
            feed_zone_width=parse_option(feed_zone_width, "length", "--feed-zone-width"),
            t_change=parse_option(t_change, "time", "--t-change"),
            feed_delay=parse_option(feed_delay, "time", "--feed-delay"),
            reference_window=parse_option(reference_window, "time", "--reference-window"),
            fit_range=parse_fit_range(fit_range),
            **({"cg": cg, "cg_width": parse_option(cg_width, "length", "--cg-width")}
               if cg else {}), **cg_options,
            **({"chunks": {"path": chunks, "ave": chunk_ave, "norm": chunk_norm}}
               if chunks is not None else {}),
        )
        n = ds.sizes
        typer.echo(f"wrote {output}: {n['t']} times x {n['x']} x-bins x {n.get('z', 0)} "
                   f"z-bins from {ds.attrs.get('n_runs', 1)} run(s); "
                   f"phi_bar = {ds.attrs['phi_bar']:.4f}")
        for line in analysis_notes(ds):
            typer.echo(line)


def _cg_options(cg, contacts, contact_columns) -> dict:
    """``{"options": CGOptions(...)}`` for --contacts / --contact-columns ({} without)."""
    from ..errors import HeapflowError

    if (contacts or contact_columns) and not cg:
        raise HeapflowError("--contacts: with --cg (the contact stress is a coarse-grained "
                            "field)")
    if not (cg and (contacts or contact_columns)):
        return {}
    from ..analysis.cg import CGOptions
    from ..io.local_dump import contact_files, parse_roles

    parse_roles(contact_columns)  # a bad role fails before any reading
    return {"options": CGOptions(contacts=tuple(contact_files(contacts)) if contacts else (),
                                 contact_columns=contact_columns)}


def _warn_implausible(width, gap, diameter, q1, q2) -> None:
    """One warning line per implausible --width, --gap, --diameter, --q1, --q2."""
    from ..heap.config import plausibility_warnings
    from ..units import parse_option

    given = {k: parse_option(v, kind, f"--{k}") for k, v, kind in (
        ("width", width, "length"), ("gap", gap, "length"),
        ("diameter", diameter, "length"), ("q1", q1, "flux"), ("q2", q2, "flux"))}
    for line in plausibility_warnings(**{k: (f"--{k}", v) for k, v in given.items()
                                         if k in ("width", "gap", "diameter")}) + \
            plausibility_warnings(flux=("--q1", given["q1"])) + \
            plausibility_warnings(flux=("--q2", given["q2"])):
        typer.echo(f"heapflow: warning: {line}", err=True)
