"""The scene's step plan: its operations, in the order they run at an event step.

:data:`STEP_PLAN` is the one written statement of that order. The scene
(:class:`heapflow.heap.scene.HeapScene`) runs the engine uninterrupted up to the next
step at which an operation's trigger may fire (:meth:`HeapScene.next_event`, from the
triggers of this plan), then walks the plan: each operation runs when it is enabled and
its trigger fired in (the previous event step, this step]
(:func:`heapflow.dem.triggers.fired`); an operation without a trigger runs at every event
step. A trigger is read when its operation's turn comes, so an earlier operation (a stage
change that starts sampling) schedules a later one at this very step. After the plan the
scene records the event step, updates the progress and writes a checkpoint when one is
due (wall clock, t = 0, a signal, the end).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass


def _always(scene) -> bool:
    return True


@dataclass(frozen=True)
class SceneOperation:
    """One operation of the step plan: its name and one-line description (docs), its
    trigger (``scene -> Trigger | None``; None as a function: untriggered, runs at every
    event step; returning None: not scheduled now), whether it is enabled now, and its
    action (``scene -> None``)."""

    name: str
    description: str
    action: Callable
    trigger: Callable | None = None
    enabled: Callable = _always


def _stage(scene) -> None:
    scene.stage_changes(scene.step)


def _insert(scene) -> None:
    scene.feed.insert(scene.engine, scene.step, scene.feed_time())


def _snapshot(scene) -> None:
    scene.snapshot()
    scene.next_snap = scene.step + scene.n_snap if scene.n_snap else None


def _steady(scene) -> None:
    scene.steady_due = False
    scene.steady = scene.check_steady()


STEP_PLAN: tuple[SceneOperation, ...] = (
    SceneOperation(
        "stage", "stage changes: relax -> q1 after preparation.relax_time, sampling on, "
        "q1 -> main at t = 0 (the fill ends on a measured surface, in sample)", _stage),
    SceneOperation(
        "insert", "the feed's particles due now (every feeder.interval_steps, or the "
        "replayed batch); with feeder.ballistic they join the stream in flight",
        _insert, trigger=lambda scene: scene.feed.trigger()),
    SceneOperation(
        "sample", "every sampling.interval: the fields, the surface the feed and the "
        "skipping use, the feed record; a window closes every sampling.window",
        lambda scene: scene.sample(), trigger=lambda scene: scene.sample_trigger()),
    SceneOperation(
        "skip", "every static_bed.interval, not while the built heap relaxes: freeze, "
        "release and remove the static bed", lambda scene: scene.skip_static_bed(),
        trigger=lambda scene: scene.skip_trigger(),
        enabled=lambda scene: scene.stage != "relax"),
    SceneOperation(
        "snapshot", "every sampling.snapshot_interval: the particles (and contact forces) "
        "to run.h5", _snapshot, trigger=lambda scene: scene.snapshot_trigger()),
    SceneOperation(
        "steady check", "at t = 0: the steady-state check over preparation.steady_window",
        _steady, enabled=lambda scene: scene.steady_due),
)


def run_plan(scene, plan=STEP_PLAN) -> None:
    """Walk ``plan`` at the scene's current event step (see the module docstring)."""
    from ..dem.triggers import fired

    s, prev = scene.step, scene.previous
    for op in plan:
        if not op.enabled(scene):
            continue
        if op.trigger is None or fired(op.trigger(scene), prev, s):
            op.action(scene)


def plan_triggers(scene, plan=STEP_PLAN) -> dict:
    """The triggers of the plan's triggered operations as the scene's state is now."""
    return {op.name: op.trigger(scene) for op in plan if op.trigger is not None}
