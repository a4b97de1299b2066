"""One scene for every engine: both engines implement the engine interface, and
``heapflow simulate`` with either engine runs through the same HeapScene operations."""

import collections

import numpy as np
import pytest

from conftest import tiny_heap_config
from heapflow.dem.triggers import AtSteps, On, Periodic, fired
from heapflow.engines import Engine
from heapflow.engines.numba import NumbaEngine
from heapflow.heap import run_heap
from heapflow.heap.scene import HeapScene

SCENE_OPERATIONS = ("start_new", "begin_q1", "begin_main", "run_events", "sample",
                    "skip_static_bed", "snapshot", "check_steady", "checkpoint", "finish")
SKIP = {"freeze_depth": 0.008, "remove_depth": 0.016, "interval": 0.005, "rest_speed": 0.01}


@pytest.fixture
def recorder(monkeypatch):
    """Counts the calls of the scene's operations and the engine interface's methods."""
    calls = collections.Counter()
    engines = []

    def wrap(cls, name, tag):
        original = getattr(cls, name)

        def recorded(self, *a, **k):
            calls[(tag, name)] += 1
            if tag == "scene" and name == "start_new":
                out = original(self, *a, **k)
                engines.append(self.engine)
                return out
            return original(self, *a, **k)

        monkeypatch.setattr(cls, name, recorded)

    for name in SCENE_OPERATIONS:
        wrap(HeapScene, name, "scene")
    return calls, engines, wrap


def scene_calls(calls):
    return {name for (tag, name), n in calls.items() if tag == "scene" and n}


def test_a_trigger_fires_once_per_firing_step_between_events():
    p = Periodic(10)
    assert fired(p, 0, 10) and not fired(p, 10, 19) and fired(p, 19, 20)
    assert fired(Periodic(10, 5), 5, 25) and not fired(Periodic(10, 5), 5, 14)
    assert fired(On(7), 3, 9) and not fired(On(7), 7, 20) and not fired(None, 0, 10)
    at = AtSteps([30, 10, 20, 20])
    assert at.next(10) == 20 and at.next(30) is None and at(20) and not at(21)
    assert fired(at, 11, 25) and not fired(at, 20, 29)
    # with every firing step visited, "fired since the previous step" is "fires now"
    steps = np.arange(1, 101)
    assert [s for s in steps if fired(Periodic(7), s - 1, s)] == \
        [s for s in steps if Periodic(7)(s)]


def test_the_numba_engine_implements_the_interface(tmp_path, recorder):
    calls, engines, wrap = recorder
    for name in ("advance", "gather", "add_particles", "remove_particles", "freeze",
                 "save"):
        wrap(NumbaEngine, name, "engine")
    run_heap(tiny_heap_config(static_bed=SKIP, run={"duration": 0.01},
                              preparation={"duration": 0.04, "steady_window": 0.02}),
             tmp_path / "run", progress=False)
    assert isinstance(engines[0], NumbaEngine) and isinstance(engines[0], Engine)
    assert scene_calls(calls) == set(SCENE_OPERATIONS)
    for name in ("advance", "gather", "add_particles", "remove_particles", "freeze", "save"):
        assert calls[("engine", name)] > 0, name


def test_both_engines_go_through_the_same_scene_operations(tmp_path, recorder):
    pytest.importorskip("lammps")
    from heapflow.backends.lammps import LammpsEngine, run_lammps
    from heapflow.backends.lammps_env import LammpsError

    calls, engines, wrap = recorder
    cfg = tiny_heap_config(static_bed=SKIP, run={"duration": 0.01},
                           preparation={"duration": 0.04, "steady_window": 0.02})
    run_heap(cfg, tmp_path / "numba", progress=False)
    numba_calls = scene_calls(calls)
    calls.clear()
    try:
        run_lammps(cfg, tmp_path / "lammps", progress=False)
    except LammpsError as exc:  # pragma: no cover - a LAMMPS without GRANULAR
        pytest.skip(str(exc))
    assert isinstance(engines[1], LammpsEngine) and isinstance(engines[1], Engine)
    assert scene_calls(calls) == numba_calls == set(SCENE_OPERATIONS)


def test_the_cost_model_follows_a_growing_heap():
    from heapflow.heap.scene import CostModel, format_duration

    cost, growth = 2e-7, 0.05  # s per particle-step; particles per step
    model = CostModel(smoothing=0.5)
    wall, active = 0.0, 1000.0
    for step in range(0, 20001, 1000):
        if step:
            mean = active - 0.5 * growth * 1000
            wall += cost * 1000 * mean
        model.update(step, active, wall)
        active += growth * 1000
    active -= growth * 1000
    left = model.remaining(20000, 40000, active)
    exact = cost * 20000 * (active + 0.5 * growth * 20000)
    assert left == pytest.approx(exact, rel=0.02)
    assert model.remaining(20000, None, active) is None
    assert format_duration(3900) == "1 h 05 min" and format_duration(None) == "?"


def test_a_batch_of_frozen_particles_does_not_zero_the_estimate():
    """Static-bed skipping freezes particles in batches: one steep fall of the active
    count must not be extrapolated over the rest of the run (it read "left ~0 s")."""
    from heapflow.heap.scene import CostModel

    model = CostModel()
    model.update(0, 10000, 0.0)
    model.update(1000, 10000, 1.0)
    model.update(1100, 8000, 1.1)  # 2000 frozen at once
    left = model.remaining(1100, 1_000_000, 8000)
    per_step = model.cost * 8000
    assert 0.5 * per_step * 998_900 <= left <= 2.0 * per_step * 998_900


def test_a_run_logs_its_remaining_time_at_checkpoints(tmp_path):
    out = tmp_path / "run"
    run_heap(tiny_heap_config(run={"duration": 0.01}), out, progress=False)
    log = (out / "log.txt").read_text()
    assert "of wall time to the end" in log


def test_the_architecture_doc_lists_the_step_plan_as_the_code_states_it():
    """docs/architecture.md's numbered step list is heap.plan.STEP_PLAN, in order."""
    import re
    from pathlib import Path

    from heapflow.heap.plan import STEP_PLAN

    doc = (Path(__file__).resolve().parent.parent / "docs" / "architecture.md").read_text()
    block = doc.split("<!-- step plan: begin -->")[1].split("<!-- step plan: end -->")[0]
    rows = re.findall(r"^(\d+)\. \*\*(.+?)\*\*: (.+)$", block, flags=re.M)
    assert [(int(n), name, text) for n, name, text in rows] == [
        (i + 1, op.name, op.description) for i, op in enumerate(STEP_PLAN)]


def test_both_feed_strategies_have_what_the_feed_protocol_asks():
    """heap.feeding.Feed names every feed attribute the scene uses; LiveFeed and
    ReplayFeed have them all."""
    import inspect
    import re
    from pathlib import Path

    from heapflow.heap import feeding

    wanted = {n for n in dir(feeding.Feed) if not n.startswith("_")} | set(
        feeding.Feed.__annotations__)
    used = set(re.findall(r"self\.feed\.([a-z_0-9]+)",
                          Path(feeding.__file__).with_name("scene.py").read_text()))
    assert used <= wanted, used - wanted
    for cls in (feeding.LiveFeed, feeding.ReplayFeed):
        src = inspect.getsource(cls)  # instance attributes are set in __init__
        missing = [n for n in wanted if not hasattr(cls, n) and f"self.{n} =" not in src]
        assert not missing, (cls.__name__, missing)
