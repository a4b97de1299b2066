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
    """Particles at one instant, SI: ``time`` (s, t = 0 at the feed change),
    ``position (N,3)`` (m), ``velocity_x (N)`` (m/s), ``radius (N)`` (m); ``type (N)``:
    the LAMMPS atom type per particle when the source has one (dumps with a ``type``
    column), else None; ``velocity_z (N)`` (m/s, up positive) where the source has it
    (snapshots, dumps with a ``vz`` column), else None: it keeps the falling feed
    stream out of the surface (:data:`heapflow.analysis.fields.FALLING_SPEED`)."""

    time: float
    position: np.ndarray
    velocity_x: np.ndarray
    radius: np.ndarray
    type: np.ndarray | None = None
    velocity_z: np.ndarray | None = None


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
            yield Frame(time=s.time, position=s.position, velocity_x=s.velocity[:, 0],
                        radius=s.radius, velocity_z=s.velocity[:, 2])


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
