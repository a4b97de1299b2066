"""Frame-by-frame analyses in the shape of MDAnalysis' ``AnalysisBase``.

An analysis is constructed on a sequence of :class:`Frame` objects (particle snapshots
from ``run.h5``, LAMMPS dump frames, ...), and ``run()`` calls ``_prepare()`` once,
``_single_frame(frame)`` for every frame and ``_conclude()`` once. Results live in
``self.results``; reading them before ``run()`` is an error that says so.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import HeapflowError


@dataclass
class Frame:
    """Particles at one instant, SI, the one frame type of every analysis (the binning,
    the coarse-graining, the surface finders): ``time`` (s, t = 0 at the feed change),
    ``position (N,3)`` (m), ``velocity (N,3)`` (m/s), ``radius (N)`` (m); where the
    source has them: ``ids (N)``, ``frozen (N)`` (frozen or static particles, whose mutual
    contacts are not evaluated), ``contacts`` ({ids_a, ids_b, force (P,3) N on a from
    b}), ``type (N)`` (the LAMMPS atom type), ``step`` (the source's time step number).
    ``has_velocity_z``: False for a dump without a ``vz`` column (its z velocity is then
    unknown, not zero: :attr:`velocity_z` is None, and the falling feed stream cannot be
    told from the bed, :data:`heapflow.analysis.fields.FALLING_SPEED`); ``has_velocity_y``
    the same for ``vy``. The coarse-graining needs both."""

    time: float
    position: np.ndarray
    velocity: np.ndarray
    radius: np.ndarray
    ids: np.ndarray | None = None
    frozen: np.ndarray | None = None
    contacts: dict | None = None
    type: np.ndarray | None = None
    step: int | None = None
    has_velocity_z: bool = True
    has_velocity_y: bool = True

    @property
    def velocity_x(self) -> np.ndarray:
        """u of every particle (m/s), contiguous."""
        return np.ascontiguousarray(self.velocity[:, 0])

    @property
    def velocity_z(self) -> np.ndarray | None:
        """w of every particle (m/s, up positive), None where the source has none."""
        return np.ascontiguousarray(self.velocity[:, 2]) if self.has_velocity_z else None

    @classmethod
    def from_columns(cls, time, position, velocity_x, radius, velocity_z=None,
                     velocity_y=None, **optional) -> Frame:
        """A frame from per-component velocities (missing ones zero; a missing
        ``velocity_z`` is unknown: ``has_velocity_z`` False)."""
        vx = np.asarray(velocity_x, dtype=float)
        zero = np.zeros_like(vx)
        vel = np.column_stack([vx, zero if velocity_y is None else velocity_y,
                               zero if velocity_z is None else velocity_z])
        return cls(time, position, vel, radius, has_velocity_z=velocity_z is not None,
                   has_velocity_y=velocity_y is not None, **optional)


def require_increasing(t, where: str) -> None:
    """Raise a one-line HeapflowError unless the times ``t`` (s) increase strictly:
    a time axis that repeats or goes back (frames read in name order, a duplicated
    dump) would otherwise give a wrong answer, not an error."""
    t = np.asarray(t, dtype=float)
    if t.size < 2:
        return
    d = np.diff(t)
    bad = np.flatnonzero(~(d > 0))
    if bad.size:
        i = int(bad[0])
        how = "repeats" if d[i] == 0 else ("goes back" if d[i] < 0 else "is not finite")
        raise HeapflowError(
            f"{where}: the time axis {how} at t = {t[i]:.6g} s -> {t[i + 1]:.6g} s "
            f"(entries {i} and {i + 1} of {t.size}); times must increase")


class Results(dict):
    """A dict whose keys are also attributes (``results.surface_height``)."""

    def __getattr__(self, name):
        try:
            return self[name]
        except KeyError:
            raise AttributeError(f"no result {name!r}") from None


class _NotRun:
    def __init__(self, owner: str):
        self._owner = owner

    def __getattr__(self, name):
        raise HeapflowError(f"{self._owner}: results read before run()")

    def __getitem__(self, name):
        raise HeapflowError(f"{self._owner}: results read before run()")


class AnalysisBase:
    """Base class: subclasses implement ``_prepare``, ``_single_frame``, ``_conclude``."""

    def __init__(self, frames: Iterable[Frame], progress: bool = False):
        self._frames = frames
        self.progress = progress
        self.results = _NotRun(type(self).__name__)
        self.n_frames = 0

    def _prepare(self) -> None:
        pass

    def _single_frame(self, frame: Frame) -> None:
        raise NotImplementedError

    def _conclude(self) -> None:
        pass

    def _iter(self, start, stop, step) -> Iterator[Frame]:
        it = iter(self._frames)
        if start is not None or stop is not None or step is not None:
            it = itertools.islice(it, start, stop, step)
        return it

    def run(self, start: int | None = None, stop: int | None = None,
            step: int | None = None) -> AnalysisBase:
        """Analyse frames ``[start:stop:step]``; returns ``self``."""
        self.results = Results()
        self._prepare()
        it = self._iter(start, stop, step)
        total = len(self._frames) if isinstance(self._frames, Sequence | FrameSource) else None
        if self.progress:
            from rich.progress import track

            it = track(it, total=total, description=type(self).__name__)
        self.n_frames = 0
        for frame in it:
            self._single_frame(frame)
            self.n_frames += 1
        if self.n_frames == 0:
            raise HeapflowError(f"{type(self).__name__}: no frames to analyse")
        self._conclude()
        return self


class FrameSource:
    """A re-iterable sequence of frames with a known length."""

    def __len__(self) -> int:  # pragma: no cover - abstract
        raise NotImplementedError

    def __iter__(self) -> Iterator[Frame]:  # pragma: no cover - abstract
        raise NotImplementedError


class RunSnapshotFrames(FrameSource):
    """Frames from the ``/snapshots`` of a ``run.h5`` (plus ``/static``: the whole heap)."""

    def __init__(self, run, include_static: bool = True, t_min=-np.inf, t_max=np.inf):
        self.run = run
        self.include_static = include_static
        times = run.snapshot_times()
        self._keys = [k for k, t in zip(run.snapshot_keys(), times, strict=True)
                      if t_min <= t <= t_max]

    def __len__(self) -> int:
        return len(self._keys)

    def __iter__(self) -> Iterator[Frame]:
        for k in self._keys:
            s = self.run.snapshot(k, include_static=self.include_static)
            yield Frame(time=float(s.time), position=s.position, velocity=s.velocity,
                        radius=s.radius, ids=s.ids, frozen=s.frozen | s.static,
                        contacts=s.contacts, step=int(s.step))


class DumpFrames(FrameSource):
    """Frames from LAMMPS text dumps, in time order.

    The time of a frame is its ``ITEM: TIME`` when every frame has one, else ``timestep *
    dt``; frames are ordered by it (not by file name) and ``t_change`` is subtracted so
    that t = 0 is the feed change. Duplicated frames are refused. The series and its
    checks are :class:`heapflow.analysis.dumpset.DumpSeries` (``series``).
    """

    def __init__(self, paths: Sequence[str | Path], dt: float | None = None,
                 t_change: float = 0.0, units: str | None = None):
        from .dumpset import DumpSeries

        self.series = DumpSeries(paths, dt=dt, t_change=t_change, units=units)
        self.paths = self.series.paths

    def __len__(self) -> int:
        return len(self.series)

    def __iter__(self) -> Iterator[Frame]:
        return iter(self.series)
