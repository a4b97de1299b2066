"""The frames the coarse-graining reads (:mod:`heapflow.analysis.cg`): the analyses' one
:class:`~heapflow.analysis.base.Frame` (``Particles`` here is the same class), from a run
store's snapshots (:class:`~heapflow.analysis.base.RunSnapshotFrames`) or from LAMMPS
dumps in time order (:class:`~heapflow.analysis.dumpset.DumpSeries`, which the binning
reads too), with, for dumps, the contact forces of LAMMPS ``dump local`` files matched
by timestep (:func:`with_contacts`)."""

from __future__ import annotations

from collections.abc import Iterable, Iterator

from ..errors import DataFileError
from .base import Frame, RunSnapshotFrames

#: The coarse-graining's name for the one frame type.
Particles = Frame


def run_store_frames(run, include_static: bool = True) -> Iterator[Frame]:
    """The snapshots of an open run store (plus ``/static``: the whole heap), with ids,
    the frozen flags and the contact forces."""
    return iter(RunSnapshotFrames(run, include_static=include_static))


def with_contacts(frames: Iterable[Frame], contacts, contact_columns=None,
                  units: str | None = None, notes: list | None = None,
                  mirror: bool = False) -> Iterator[Frame]:
    """``frames`` (dump frames with ``step`` and ``ids``, in time order) with the contact
    forces of LAMMPS ``dump local`` files ``contacts`` (:mod:`heapflow.io.local_dump`,
    roles ``contact_columns``, ``units`` for files without ``ITEM: UNITS``) attached by
    timestep; a frame with no contact frame of its step has none. ``mirror``: the frames
    are mirrored (x -> W - x, a heap fed at x = W): so are the forces' x components.
    ``notes`` collects what the matching found."""
    from ..io.local_dump import iter_contact_frames

    damaged: list[str] = []
    by_step = {}
    for cf in iter_contact_frames(contacts, contact_columns, units, damaged):
        by_step[cf.timestep] = cf  # contact frames are small beside the atom frames
    matched = unmatched = 0
    for fr in frames:
        cf = by_step.get(fr.step)
        if cf is None:
            unmatched += 1
        else:
            if fr.ids is None:
                raise DataFileError(f"--contacts {contacts[0]}: the atom dumps have no id "
                                    "column (the contact rows name atoms by id)")
            force = cf.force.copy()
            if mirror:
                force[:, 0] = -force[:, 0]
            fr.contacts = {"ids_a": cf.ids_a, "ids_b": cf.ids_b, "force": force}
            matched += 1
        yield fr
    if matched == 0:
        raise DataFileError(f"--contacts {contacts[0]}: no contact frame has the timestep "
                            "of an atom frame")
    if notes is not None:
        notes.append(f"contact forces from {len(contacts)} LAMMPS dump local file(s): "
                     f"{matched} atom frames matched, {unmatched} without contacts"
                     + (f"; {'; '.join(damaged)}" if damaged else ""))


__all__ = ["Particles", "run_store_frames", "with_contacts"]
