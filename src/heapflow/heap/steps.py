"""A heap run's durations in steps of dt: the one place where seconds become steps.

Every count is ``round(seconds / dt)`` (at least 1 where a period must be), so that two
engines, a resumed run and a branched run agree on every event step; a period an engine
can only honour on its event stride (LAMMPS's insertion batches: snapshots, the deck's
dumps and restarts) is rounded once more, to whole strides (:func:`steps_on_stride`).
"""

from __future__ import annotations

from dataclasses import dataclass


def steps_of(seconds: float, dt: float) -> int:
    """``seconds`` (s) in steps of ``dt`` (s), rounded to the nearest step."""
    return int(round(seconds / dt))


def steps_on_stride(seconds: float, dt: float, stride: int) -> int:
    """A period of ``seconds`` in steps of ``dt`` on whole multiples of ``stride`` steps
    (an engine's event stride, LAMMPS's insertion batch), at least one stride."""
    return max(stride, int(round(seconds / dt / stride)) * stride)


@dataclass(frozen=True)
class StepCounts:
    """The config's durations in steps (see the module docstring)."""

    sample: int
    """Steps between samples (``sampling.interval``; at least 1)."""
    window: int
    """Samples per averaging window (``sampling.window / sampling.interval``; >= 1)."""
    skip: int
    """Steps between static-bed passes (``static_bed.interval``; at least 1)."""
    snapshot: int
    """Steps between snapshots (``sampling.snapshot_interval``; 0: first and last only)."""
    relax: int
    """The packed heap's settling (``preparation.relax_time``)."""
    fill_max: int
    """The longest fill (``preparation.fill_max_time``)."""
    prep: int
    """The q1 stage (``preparation.duration``)."""
    main: int
    """After the change (``run.duration``)."""

    @property
    def window_steps(self) -> int:
        """Steps of one averaging window."""
        return self.sample * self.window


def step_counts(cfg) -> StepCounts:
    """The :class:`StepCounts` of a resolved heap config."""
    dt, s, p = cfg.dt, cfg.sampling, cfg.preparation
    return StepCounts(
        sample=max(1, steps_of(s.interval, dt)),
        window=max(1, int(round(s.window / s.interval))),
        skip=max(1, steps_of(cfg.static_bed.interval, dt)),
        snapshot=steps_of(s.snapshot_interval, dt) if s.snapshot_interval else 0,
        relax=steps_of(p.relax_time, dt),
        fill_max=steps_of(p.fill_max_time, dt),
        prep=steps_of(p.duration, dt),
        main=steps_of(cfg.run.duration, dt),
    )
