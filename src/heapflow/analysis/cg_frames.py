"""The frames the coarse-graining reads (:mod:`heapflow.analysis.cg`): the particles at
one instant (:class:`Particles`), from a run store's snapshots or from LAMMPS text dumps
(with, for dumps, the contact forces of LAMMPS ``dump local`` files)."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from ..errors import DataFileError, HeapflowError


@dataclass
class Particles:
    """Particles at one instant (SI): ``time`` (s), ``position (N,3)`` (m),
    ``velocity (N,3)`` (m/s), ``radius (N)`` (m); optionally ``ids (N)``, ``frozen (N)``
    (frozen or static particles, whose mutual contacts are not evaluated) and
    ``contacts`` ({ids_a, ids_b, force (P,3) N on a from b})."""

    time: float
    position: np.ndarray
    velocity: np.ndarray
    radius: np.ndarray
    ids: np.ndarray | None = None
    frozen: np.ndarray | None = None
    contacts: dict | None = None



def run_store_frames(run, include_static: bool = True) -> Iterator[Particles]:
    """The snapshots of an open run store (plus ``/static``: the whole heap) as
    :class:`Particles`, with the full velocity vector."""
    for k in run.snapshot_keys():
        s = run.snapshot(k, include_static=include_static)
        yield Particles(time=float(s.time), position=s.position, velocity=s.velocity,
                        radius=s.radius, ids=s.ids, frozen=s.frozen | s.static,
                        contacts=s.contacts)


#: Dump columns the CG fields need.
DUMP_COLUMNS = ("x", "y", "z", "vx", "vy", "vz", "radius")


def dump_frames(paths, dt: float | None = None, t_change: float = 0.0,
                units: str | None = None, contacts=None,
                contact_columns=None, notes: list | None = None) -> Iterator[Particles]:
    """Frames of LAMMPS text dumps (``dump custom ... x y z vx vy vz radius``), in file
    order, in SI: a frame's ``ITEM: UNITS``, else ``units``, else si; the time is ``ITEM:
    TIME`` or ``timestep * dt`` (s), minus ``t_change``. A time that does not increase is
    an error. ``contacts``: LAMMPS ``dump local`` contact files
    (:mod:`heapflow.io.local_dump`, roles ``contact_columns``), matched to the atom frames
    by timestep (a frame with no contact frame of its step has none; the atom dumps need
    an ``id`` column); ``notes`` collects what the matching found."""
    from ..io.dump import iter_dump, unit_scales

    last = -np.inf
    pending = None
    damaged: list[str] = []
    matched = unmatched = 0
    if contacts:
        from ..io.local_dump import iter_contact_frames

        cframes = iter_contact_frames(contacts, contact_columns, units, damaged)
        pending = next(cframes, None)
    for p in paths:  # frames that are not whole are left out (checked by the caller)
        for fr in iter_dump(p, required=DUMP_COLUMNS, damaged=[]):
            if fr.units is not None and units is not None and fr.units != units.lower():
                raise DataFileError(f"--units {units}: {p} says ITEM: UNITS {fr.units}; "
                                    "leave --units out")
            L, T = unit_scales(fr.units or units or "si")
            if fr.time is not None:
                t = fr.time * T
            elif dt is not None:
                t = fr.timestep * dt
            else:
                raise HeapflowError(f"{p}: timestep {fr.timestep} has no 'ITEM: TIME'; give "
                                    "the time step (--dt)")
            t -= t_change
            if not t > last:
                raise DataFileError(f"{p}: frame time {t:g} s does not increase (previous "
                                    f"{last:g} s); order the dump files by time")
            last = t
            vel = np.column_stack([fr["vx"], fr["vy"], fr["vz"]]) * (L / T)
            cf = None
            if contacts:
                if "id" not in fr:
                    raise DataFileError(f"{p}: --contacts needs an id column in the atom "
                                        "dumps (the contact rows name atoms by id)")
                while pending is not None and pending.timestep < fr.timestep:
                    pending = next(cframes, None)
                if pending is not None and pending.timestep == fr.timestep:
                    cf, matched = pending.as_contacts(), matched + 1
                else:
                    unmatched += 1
            yield Particles(time=t, position=fr.position * L, velocity=vel,
                            radius=fr["radius"] * L,
                            ids=fr["id"] if "id" in fr else None, contacts=cf)
    if contacts:
        if matched == 0:
            raise DataFileError(f"--contacts {contacts[0]}: no contact frame has the "
                                "timestep of an atom frame")
        if notes is not None:
            notes.append(f"contact forces from {len(contacts)} LAMMPS dump local file(s): "
                         f"{matched} atom frames matched, {unmatched} without contacts"
                         + (f"; {'; '.join(damaged)}" if damaged else ""))


def mirrored(frame: Particles, width: float) -> Particles:
    """``frame`` seen in the mirror x -> W - x (a heap fed at x = W, so that the feed is
    at x = 0): positions, velocities and the contact forces' x components."""
    pos, vel = frame.position.copy(), frame.velocity.copy()
    pos[:, 0] = width - pos[:, 0]
    vel[:, 0] = -vel[:, 0]
    contacts = None
    if frame.contacts is not None:
        force = np.array(frame.contacts["force"], float)
        force[:, 0] = -force[:, 0]
        contacts = {**frame.contacts, "force": force}
    return dataclasses.replace(frame, position=pos, velocity=vel, contacts=contacts)


__all__ = ["DUMP_COLUMNS", "Particles", "dump_frames", "mirrored", "run_store_frames"]
