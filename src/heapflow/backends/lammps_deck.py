"""The standalone LAMMPS deck of the heap (``heapflow lammps-deck CONFIG -o DIR``):
``in.heap``, ``in.feed``, ``in.resume``, ``heap.data``, ``config.toml`` and a README, run
by any LAMMPS with the GRANULAR package with no Python (``lmp -in in.heap``, or ``mpirun
-np N lmp -in in.heap``; ``lmp -in in.resume`` continues from the latest restart). The
scene, its data file and its setup commands are those of :mod:`heapflow.backends.lammps`;
the feed is replayed from the schedule computed in advance, in batches.

Optional output beside the dumps: ``chunks.txt`` (:data:`CHUNK_COMMANDS`, LAMMPS's own
time-averaged u and phi on the analysis bins) and ``contacts.<step>.local``
(:data:`CONTACT_COMMANDS`, the contact list with forces, :mod:`heapflow.io.local_dump`).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from ..config import write_toml
from ..errors import ConfigError
from ..heap.steps import steps_on_stride
from ..io.rundir import RunDir
from .lammps import (
    BALANCE,
    DUMP_COLUMNS,
    DUMP_MODIFY,
    LammpsScene,
    batch_steps,
    build_scene,
    data_file_text,
    head_commands,
    insertion_commands,
    setup_commands,
)
from .lammps_contact import DEFAULT_SIZE_CLASSES, contact_spread

#: the deck's ``fix ave/chunk`` (``write_deck(chunks=True)``): heapflow's 10 mm x 2 mm bins
#: from x = 0 and z = 0, samples every {n} steps, {r} per block, a block every {f} steps
CHUNK_COMMANDS = ("compute heapbins all chunk/atom bin/2d x 0.0 0.01 z 0.0 0.002 units box\n"
                  "fix heapchunks all ave/chunk {n} {r} {f} heapbins vx density/mass "
                  "density/number norm all ave one format \" %.10g\"")
#: the deck's contact list (``write_deck(contacts=True)``): per touching pair the two atom
#: ids, the normal force on the first (fx fy fz) and the tangential one (p1 p2 p3 of
#: pair granular), every {n} steps (:mod:`heapflow.io.local_dump` reads it)
CONTACT_COMMANDS = ("compute contact_ids all property/local patom1 patom2\n"
                    "compute contact_forces all pair/local fx fy fz p1 p2 p3\n"
                    "dump contacts all local {n} contacts.*.local index c_contact_ids[1] "
                    "c_contact_ids[2] c_contact_forces[1] c_contact_forces[2] "
                    "c_contact_forces[3] c_contact_forces[4] c_contact_forces[5] "
                    "c_contact_forces[6]\n"
                    "dump_modify contacts time yes format float %.12g")



def write_deck(config, outdir, n_classes: int = DEFAULT_SIZE_CLASSES,
               restart_every: float = 0.1, dump_every: float | None = None,
               overwrite: bool = False, chunks: bool = False,
               contacts: bool = False) -> Path:  # fmt: skip
    """Write the standalone deck for ``config`` into ``outdir``: ``in.heap`` (start),
    ``in.feed`` (the run: insertion batches, restarts), ``in.resume`` (continue from
    ``restart/heap.restart``), ``heap.data``, ``config.toml`` and ``README.txt``.

    ``restart_every``: simulated seconds between restart files; ``dump_every``: simulated
    seconds between dumps (None: sampling.snapshot_interval, or the sampling interval when
    that is 0). ``chunks``: also write ``chunks.txt``, LAMMPS's own time-averaged u and
    phi (:data:`CHUNK_COMMANDS`: ``fix ave/chunk`` on the analysis bins, one block per
    sampling window of samples every sampling interval; ``heapflow analyze DECKDIR
    --chunks DECKDIR/chunks.txt``). ``contacts``: also write the contact list with
    forces at every dump (:data:`CONTACT_COMMANDS`: ``contacts.<step>.local``, read by
    ``heapflow analyze DECKDIR --cg gauss``). Runs with ``lmp -in in.heap`` from
    ``outdir``.
    """
    from ..heap.run import resolve_config
    from ..io.atomic import atomic_write_text

    cfg = resolve_config(config)
    # no Python driver runs the deck: nothing can decide what to freeze
    scene = dataclasses.replace(build_scene(cfg, n_classes), skipping=False)
    outdir = Path(outdir)
    if outdir.exists() and any(outdir.iterdir()) and not overwrite:
        raise ConfigError(f"{outdir}: exists and is not empty; use --overwrite")
    outdir.mkdir(parents=True, exist_ok=True)
    if dump_every is None:
        dump_every = cfg.sampling.snapshot_interval or cfg.sampling.interval
    n_dump = steps_on_stride(dump_every, scene.dt, scene.batch)
    n_restart = steps_on_stride(restart_every, scene.dt, scene.batch)
    common = setup_commands(scene, restart=False)
    dump = [
        f"dump snap all custom {n_dump} dump.*.lammpstrj {DUMP_COLUMNS}",
        f"dump_modify snap {DUMP_MODIFY}",
    ]
    if chunks:  # the analysis bins; a resumed run appends to the same file
        nrep = scene.window_steps // scene.n_sample
        chunk = CHUNK_COMMANDS.format(n=scene.n_sample, r=nrep, f=scene.window_steps)
        dump += [chunk.splitlines()[0], chunk.splitlines()[1] + " file chunks.txt"]
    if contacts:  # the particle-particle contacts with forces, at the dump steps
        dump += CONTACT_COMMANDS.format(n=n_dump).splitlines()
    header = [
        "# heapflow bounded heap, standalone LAMMPS deck (units si). Run: lmp -in in.heap",
        f"# W = {scene.W:g} m, T = {scene.T:g} m, box height {scene.H:.4g} m, dt = "
        f"{scene.dt:.4g} s, {scene.n_initial} initial + {scene.insertion.n} fed particles",
        f"# t = 0 (the feed change) is step {scene.s_zero}; the run ends at step "
        f"{scene.s_end} (t = {scene.time(scene.s_end):.4g} s)",
    ]
    heap_in = header + [
        "shell mkdir restart",
        *head_commands(),
        "read_data heap.data",
        f"reset_timestep 0 time {scene.t_begin:.12g}",
        *common,
        *dump,
        "include in.feed",
    ]
    resume_in = header + [
        "# continue from the latest restart file (contact history included)",
        *head_commands(),
        "read_restart restart/heap.restart",
        *common,
        *[ln.replace(" file chunks.txt", " append chunks.txt") for ln in dump],
        "variable resume_step equal step",
        "jump in.feed s${resume_step}",
    ]
    feed_lines = ["# the run: insertion batches (replayed feed schedule) and restart files"]
    # batch at step S: insert the particles due at S, [write a restart], label sS, run.
    # A restart at S holds the particles due at S, so in.resume jumps to label sS.
    restart = ["write_restart restart/heap.restart.tmp",
               "shell mv restart/heap.restart.tmp restart/heap.restart"]
    pre = True  # setup before the first run, after insertions and restart writes
    for s in [*batch_steps(scene), scene.s_end]:
        ins = insertion_commands(scene, s)
        feed_lines += ins
        pre = pre or bool(ins)
        last = s >= scene.s_end
        if last or (s > 0 and s % n_restart == 0):
            if last:
                feed_lines.append("run 0 post no")
            feed_lines += restart
            pre = True
        feed_lines.append(f"label s{s}")
        if last:
            break
        if s > 0 and s % scene.window_steps == 0:
            feed_lines.append(BALANCE)
            pre = True
        n = min(scene.batch, scene.s_end - s)
        feed_lines.append(f"run {n} pre {'yes' if pre else 'no'} post no")
        pre = False
    feed_lines.append('print "heapflow: run complete"')
    atomic_write_text(outdir / "heap.data", data_file_text(scene))
    atomic_write_text(outdir / "in.feed", "\n".join(feed_lines) + "\n")
    atomic_write_text(outdir / "in.resume", "\n".join(resume_in) + "\n")
    atomic_write_text(outdir / "in.heap", "\n".join(heap_in) + "\n")
    write_toml(cfg, RunDir(outdir).config, header="heapflow lammps-deck: resolved config")
    atomic_write_text(outdir / "README.txt", _deck_readme(scene, n_dump, n_restart)
                      + (f"Contacts: contacts.<step>.local every {n_dump} steps (ids, normal "
                         "and tangential force of each touching pair);\n"
                         "    heapflow analyze <this folder> --cg gauss reads them.\n"
                         if contacts else ""))
    return outdir


def _deck_readme(scene: LammpsScene, n_dump: int, n_restart: int) -> str:
    sp = contact_spread(scene.cfg.particles.d_min, scene.cfg.particles.d_max,
                        scene.cfg.particles.density, scene.cfg.contact.collision_time,
                        scene.cfg.contact.restitution, n_classes=scene.n_classes)
    return f"""heapflow bounded heap: standalone LAMMPS deck
=============================================

Run (from this folder; any LAMMPS with the GRANULAR package):
    lmp -in in.heap                    # one rank
    mpirun -np 16 lmp -in in.heap      # MPI
Continue after a crash or a time limit (latest restart/heap.restart, contact history kept):
    mpirun -np 16 lmp -in in.resume

Files: in.heap (setup), in.feed (insertion batches and restarts; labels s<step>),
in.resume, heap.data (box, {scene.n_classes} diameter classes, {scene.n_initial} initial
particles), config.toml (the resolved heapflow config).
Output: dump.<step>.lammpstrj every {n_dump} steps ({DUMP_COLUMNS};
ITEM: TIME is the study time t, t = 0 at the feed change), restart/heap.restart every
{n_restart} steps. heapflow analyze <this folder> reads the dumps and config.toml.

Time step {scene.dt:.4g} s; t = 0 at step {scene.s_zero}; end at step {scene.s_end}.
Feed: {scene.insertion.n} particles scheduled in advance from the feed schedule, inserted
in batches every {scene.batch} steps in their free-fall state.
Contact: per-class k_n = m_eff (pi^2 + ln^2 e)/t_c^2, damping coeff_restitution (e exact),
t_c within {sp['tc_pair'][0]:.3f} .. {sp['tc_pair'][1]:.3f} of the target over the size
range (see heapflow docs/lammps.md).
"""
