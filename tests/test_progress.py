"""heapflow.progress: the shared progress bar (no-op when disabled, rate-limited redraws)."""

import rich.progress

from heapflow import progress as hp


def test_disabled_bar_is_a_noop():
    with hp.progress_bar(False, "x", [("t", "t = {:>9}")]) as update:
        assert update() is None
        assert update(3, 10, t="1 s") is None


def test_redraws_are_rate_limited_but_the_last_one_is_drawn(monkeypatch):
    clock = [100.0]
    monkeypatch.setattr(hp.time, "monotonic", lambda: clock[0])
    calls = []
    orig = rich.progress.Progress.update

    def spy(self, task_id, **kw):
        calls.append(kw)
        return orig(self, task_id, **kw)

    monkeypatch.setattr(rich.progress.Progress, "update", spy)
    with hp.progress_bar(True, "job", [("t", "t = {:>9}"), ("n", "{} particles")],
                         transient=True, terminal=True) as update:
        update(1, 10, t="0.1 s")  # first: drawn
        clock[0] += 0.1
        update(2, n="5")  # too soon: skipped, but remembered
        clock[0] += 0.2
        update(3)  # 0.3 s after the first draw: drawn, with the remembered values
        clock[0] += 0.01
        update(10)  # done: always drawn
    assert [c["completed"] for c in calls] == [1, 3, 10]
    assert calls[1] == {"completed": 3, "total": 10, "t": "0.1 s", "n": "5"}
    assert calls[2]["total"] == 10


def test_field_columns_use_their_format():
    col = hp._field_column("t", "t = {:>9}")
    task = rich.progress.Task(0, "job", None, 0, _get_time=lambda: 0.0, fields={"t": "2 s"})
    assert str(col.render(task)) == "t =       2 s"


def test_without_a_terminal_one_log_line_every_interval_and_one_at_the_end(monkeypatch,
                                                                          capsys):
    clock = [0.0]
    monkeypatch.setattr(hp.time, "monotonic", lambda: clock[0])
    with hp.progress_bar(True, "[bold]heap run", [("t", "t = {:>9}")]) as update:
        for k in range(1, 101):  # 100 updates, 1 s apart: lines at 1, 31, 61, 91 s, end
            clock[0] += 1.0
            update(k, 200, t=f"{k / 10:.1f} s")
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 5, lines
    assert lines[0].startswith("heap run: 1/200 (0.5 %) t = 0.1 s elapsed 0:00:01")
    assert lines[1].startswith("heap run: 31/200 (15.5 %) t = 3.1 s elapsed 0:00:31")
    # the estimate is elapsed x remaining / done: 31 s x 169 / 31
    assert lines[1].endswith("ETA 0:02:49")
    assert lines[-1].startswith("heap run: 100/200")
    assert "[bold]" not in "".join(lines)


def test_without_a_terminal_the_last_update_is_logged_once(monkeypatch, capsys):
    clock = [0.0]
    monkeypatch.setattr(hp.time, "monotonic", lambda: clock[0])
    with hp.progress_bar(True, "job", terminal=False) as update:
        update(1, 3)
        clock[0] += 1.0
        update(3, 3)
        update(3, 3)
    lines = capsys.readouterr().out.splitlines()
    assert [ln.split()[1] for ln in lines] == ["1/3", "3/3"]


def test_a_packed_heap_s_settling_shows_its_study_time_and_time_left():
    """During the settling (relax) of a packed heap the progress shows t (negative: the
    q1 stage and t = 0 are at known steps) and the wall time left in the settling, not
    the engine's time with a star and "?"."""
    from types import SimpleNamespace

    from heapflow.heap.scene import CostModel, progress_fields

    cost = CostModel()
    cost.update(0, 1000, 0.0)
    cost.update(100, 1000, 1.0)  # 1e-5 s per particle-step
    engine = SimpleNamespace(counters=lambda: {"live": 1000, "frozen": 0},
                             steps_per_second=100.0, time=100 * 2.5e-6)
    feed = SimpleNamespace(stage_end=lambda stage: 400 if stage == "relax" else None)
    scene = SimpleNamespace(engine=engine, feed=feed, stage="relax", s_zero=None, s_end=None,
                            step=100, n_prep=1000, dt=2.5e-6, cost=cost, n_removed=0)
    f = progress_fields(scene)
    assert f["t"] == f"{(100 - 400 - 1000) * 2.5e-6:.3f} s"
    assert f["eta"] == "3 s of settling, then the q1 stage"  # 300 steps x 1000 x 1e-5 s
    scene.stage = "fill"
    feed.stage_end = lambda stage: 5000
    assert "filling" in progress_fields(scene)["t"]
