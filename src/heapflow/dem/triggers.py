"""Triggers and operations (HOOMD-style): an operation runs after a step when its trigger
says so."""

from __future__ import annotations

from collections.abc import Callable


class Trigger:
    """Decides, from the step number, whether an operation runs. ``trigger(step) -> bool``.
    Combine with ``&``, ``|`` and ``~``."""

    def __call__(self, step: int) -> bool:  # pragma: no cover - abstract
        raise NotImplementedError

    def next(self, step: int) -> int | None:
        """The first step after ``step`` at which the trigger may fire (None: never).
        The simulation runs uninterrupted up to it; the default, step + 1, is always
        safe."""
        return step + 1

    def __and__(self, other):
        return And(self, other)

    def __or__(self, other):
        return Or(self, other)

    def __invert__(self):
        return Not(self)


class Periodic(Trigger):
    """True when ``step % period == phase``."""

    def __init__(self, period: int, phase: int = 0):
        if int(period) < 1:
            from ..errors import ConfigError

            raise ConfigError(f"Periodic: period must be >= 1, got {period}")
        self.period = int(period)
        self.phase = int(phase) % self.period

    def __call__(self, step):
        return step % self.period == self.phase

    def next(self, step):
        return step + 1 + (self.phase - step - 1) % self.period


class After(Trigger):
    """True for steps > ``step``."""

    def __init__(self, step: int):
        self.step = int(step)

    def __call__(self, step):
        return step > self.step

    def next(self, step):
        return max(step + 1, self.step + 1)


class Before(Trigger):
    """True for steps < ``step``."""

    def __init__(self, step: int):
        self.step = int(step)

    def __call__(self, step):
        return step < self.step

    def next(self, step):
        return step + 1 if step + 1 < self.step else None


class On(Trigger):
    """True at exactly ``step``."""

    def __init__(self, step: int):
        self.step = int(step)

    def __call__(self, step):
        return step == self.step

    def next(self, step):
        return self.step if self.step > step else None


class AtSteps(Trigger):
    """True at each of the given steps (any order; kept sorted)."""

    def __init__(self, steps):
        import numpy as np

        self.steps = np.unique(np.asarray(steps, dtype=np.int64))

    def __call__(self, step):
        import numpy as np

        i = int(np.searchsorted(self.steps, step))
        return i < self.steps.size and int(self.steps[i]) == step

    def next(self, step):
        import numpy as np

        i = int(np.searchsorted(self.steps, step, side="right"))
        return int(self.steps[i]) if i < self.steps.size else None


def fired(trigger: Trigger | None, previous: int, step: int) -> bool:
    """Whether ``trigger`` had a firing step in (previous, step]: the test a scene makes
    at an event step when its engine may not stop at every step (for an engine that
    stops at every candidate step it is ``trigger(step)``)."""
    if trigger is None:
        return False
    nxt = trigger.next(previous)
    return nxt is not None and nxt <= step


class Always(Trigger):
    """True every step."""

    def __call__(self, step):
        return True


class And(Trigger):
    def __init__(self, *triggers):
        self.triggers = triggers

    def __call__(self, step):
        return all(t(step) for t in self.triggers)

    def next(self, step):
        nxt = [t.next(step) for t in self.triggers]
        if any(s is None for s in nxt):
            return None
        return max(nxt)  # no earlier step can satisfy all of them


class Or(Trigger):
    def __init__(self, *triggers):
        self.triggers = triggers

    def __call__(self, step):
        return any(t(step) for t in self.triggers)

    def next(self, step):
        nxt = [t.next(step) for t in self.triggers]
        nxt = [s for s in nxt if s is not None]
        return min(nxt) if nxt else None


class Not(Trigger):
    def __init__(self, trigger):
        self.trigger = trigger

    def __call__(self, step):
        return not self.trigger(step)


class Operation:
    """Something the simulation runs after a step when ``trigger(sim.step)`` is true:
    an inserter, a freezer, a sampler, a writer. Subclass and implement ``act(sim)``.

    Operations run in the order of ``sim.operations``. They may add, remove, freeze or
    move particles and walls through the simulation's methods. Writers must only read.
    """

    def __init__(self, trigger: Trigger | int = 1):
        self.trigger = Periodic(trigger) if isinstance(trigger, int) else trigger

    def act(self, sim) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def attach(self, sim) -> None:
        """Called when the operation is added to a simulation."""


class Callback(Operation):
    """Run ``fn(sim)`` on a trigger."""

    def __init__(self, fn: Callable, trigger: Trigger | int = 1):
        super().__init__(trigger)
        self.fn = fn

    def act(self, sim):
        self.fn(sim)
