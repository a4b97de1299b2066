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
                         transient=True) as update:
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
