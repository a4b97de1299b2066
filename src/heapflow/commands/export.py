"""``heapflow export RUNDIR --format lammps-dump|vtk``: snapshots for OVITO and ParaView."""

from __future__ import annotations

from pathlib import Path

import typer


def export_run(rundir: Path, fmt: str, out: Path | None = None,
               include_static: bool = True) -> Path:
    """Write every snapshot of ``RUNDIR/run.h5`` (with the ``/static`` record, so each frame
    is the whole heap) as one LAMMPS text dump (``RUNDIR/export/run.dump``: columns id
    type x y z vx vy vz radius; type 1 free, 2 frozen, 3 static) or as VTK PolyData files
    with a ParaView collection (``RUNDIR/export/run.pvd``). Returns the written path."""
    import numpy as np

    from ..errors import ConfigError
    from ..io.runstore import open_run

    rundir = Path(rundir)
    out = Path(out) if out is not None else rundir / "export"
    if fmt not in ("lammps-dump", "vtk"):
        raise ConfigError(f"--format: {fmt!r} is not 'lammps-dump' or 'vtk'")
    with open_run(rundir) as run:
        if not run.has_snapshots:
            raise ConfigError(f"{run.path}: holds no snapshots to export")
        box = np.array([[0.0, run.width], [0.0, run.gap],
                        [0.0, float(run.attrs.get("height", 1.0))]])

        def frames():
            for snap in run.iter_snapshots(include_static=include_static):
                kind = np.where(snap.static, 3, np.where(snap.frozen, 2, 1))
                yield snap, kind

        if fmt == "lammps-dump":
            from ..io.dump import write_dump

            def dump_frames():
                for snap, kind in frames():
                    v = snap.velocity
                    yield {"timestep": snap.step, "time": snap.time, "box": box,
                           "id": snap.ids, "type": kind, "x": snap.position[:, 0],
                           "y": snap.position[:, 1], "z": snap.position[:, 2],
                           "vx": v[:, 0], "vy": v[:, 1], "vz": v[:, 2],
                           "radius": snap.radius}

            out.mkdir(parents=True, exist_ok=True)
            return write_dump(out / "run.dump", dump_frames())
        from ..io.vtk import write_pvd, write_vtp

        out.mkdir(parents=True, exist_ok=True)
        entries = []
        for i, (snap, kind) in enumerate(frames()):
            name = f"snapshot_{i:06d}.vtp"
            write_vtp(out / name, snap.position, {
                "id": snap.ids, "radius": snap.radius, "velocity": snap.velocity,
                "type": kind.astype(np.int32)})
            entries.append((snap.time, name))
        return write_pvd(out / "run.pvd", entries)


def register(app: typer.Typer) -> None:
    @app.command("export")
    def export_cmd(
        rundir: Path = typer.Argument(..., help="Run directory (with run.h5)."),
        fmt: str = typer.Option(..., "--format", help="lammps-dump (OVITO) or vtk (ParaView)."),
        output: Path = typer.Option(None, "-o", "--output",
                                    help="Folder to write (default RUNDIR/export)."),
        no_static: bool = typer.Option(False, "--no-static",
                                       help="Leave out the static-bed record."),
    ):
        """Export a run's particle snapshots for OVITO (LAMMPS dump) or ParaView (VTK)."""
        path = export_run(rundir, fmt, output, include_static=not no_static)
        typer.echo(f"wrote {path}")
