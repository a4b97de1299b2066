"""One progress bar for every long job (video tracking, rendering, DEM and LAMMPS runs).

    with progress_bar(True, "surface a.mp4", [("frames", "{:>11}")]) as update:
        for n in range(1, total + 1):
            ...
            update(n, total, frames=f"{n}/{total}")

The bar is a rich :class:`~rich.progress.Progress` with the label, a bar, the given field
columns and the estimated time remaining. Redraws are limited to one per 0.25 s (wall
clock) so that a fast loop does not spend its time drawing; the last update (completed >=
total) is always drawn. With ``enabled=False`` the yielded ``update`` does nothing and rich
is not imported.

When stdout is not a terminal (output redirected to a file, a pipe, a batch job's log),
there is no bar: one plain line every :data:`LOG_INTERVAL` seconds (and one at the end)
with the label, the steps done of the total, the fields and the elapsed time and estimated
time remaining, e.g. ``heap run: 1200/400000 (0.3 %) t = -4.9 s ... elapsed 0:00:30, ETA
2:45:10``. ``terminal=`` forces either mode.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager

#: Minimum wall-clock time between two redraws (s).
MIN_REDRAW_INTERVAL = 0.25

#: Wall-clock time between two log lines when stdout is not a terminal (s).
LOG_INTERVAL = 30.0


def _record(state: dict, completed, total, fields: dict) -> bool:
    """Keep an update's values in ``state`` (they persist until changed); returns whether
    the job is done (completed >= total)."""
    if completed is not None:
        state["completed"] = completed
    if total is not None:
        state["total"] = total
    state["fields"].update(fields)
    return state["total"] is not None and state["completed"] >= state["total"]


def _noop(completed: int | None = None, total: int | None = None, **fields: str) -> None:
    return None


def _field_column(name: str, fmt: str):
    from rich.progress import ProgressColumn
    from rich.text import Text

    class FieldColumn(ProgressColumn):
        """``fmt.format(value)`` of the task field ``name``."""

        def render(self, task):
            return Text(fmt.format(task.fields.get(name, "")))

    return FieldColumn()


def _clock(seconds: float) -> str:
    s = int(round(max(seconds, 0.0)))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


def _strip_markup(text: str) -> str:
    import re

    return re.sub(r"\[/?[a-z #0-9]*\]", "", text)


def log_line(label: str, columns: Sequence[tuple[str, str]], state: dict, now: float) -> str:
    """The plain progress line of the non-terminal mode (see the module docstring)."""
    done, total = state["completed"], state["total"]
    parts = [f"{_strip_markup(label)}:"]
    if total:
        parts.append(f"{done}/{total} ({100.0 * done / total:.1f} %)")
    elif done:
        parts.append(str(done))
    for name, fmt in columns:
        value = state["fields"].get(name, "")
        if value != "":
            parts.append(" ".join(fmt.format(value).split()))
    elapsed = now - state["start"]
    parts.append(f"elapsed {_clock(elapsed)}")
    if total and 0 < done < total and elapsed > 0:
        parts.append(f"ETA {_clock(elapsed * (total - done) / done)}")
    return " ".join(parts)


@contextmanager
def _log_progress(label: str, columns: Sequence[tuple[str, str]], stream
                  ) -> Iterator[Callable[..., None]]:
    now = time.monotonic()
    state: dict = {"completed": 0, "total": None, "fields": {}, "start": now, "last": None}

    def emit(t: float) -> None:
        state["last"] = t
        print(log_line(label, columns, state, t), file=stream, flush=True)

    def update(completed: int | None = None, total: int | None = None,
               **fields: str) -> None:
        done = _record(state, completed, total, fields)
        t = time.monotonic()
        if done and state.get("logged_done"):
            return
        if done or state["last"] is None or t - state["last"] >= LOG_INTERVAL:
            state["logged_done"] = done
            emit(t)

    yield update
    if not state.get("logged_done") and state["last"] is not None:
        emit(time.monotonic())


@contextmanager
def progress_bar(enabled: bool, label: str, columns: Sequence[tuple[str, str]] = (), *,
                 transient: bool = False, terminal: bool | None = None
                 ) -> Iterator[Callable[..., None]]:
    """Show a progress bar while the ``with`` block runs; yield its ``update``.

    ``update(completed=None, total=None, **fields)`` sets the number of steps done, the
    total number of steps (None: unknown, the bar pulses) and text fields, each shown by
    the column of the same name. ``label`` is shown before the bar (rich markup allowed);
    ``columns`` are ``(field name, format string)`` pairs, e.g. ``("t", "t = {:>9}")``,
    shown after the bar and before the time remaining. Values given to ``update`` persist
    until changed. Redraws happen at most every 0.25 s, except that an update with
    completed >= total is always drawn. ``transient``: remove the bar when done.
    With ``enabled`` false, ``update`` is a no-op. ``terminal``: draw a bar (True) or
    write a log line every :data:`LOG_INTERVAL` s (False); None: a bar only when stdout
    is a terminal.
    """
    if not enabled:
        yield _noop
        return
    if terminal is None:
        terminal = bool(getattr(sys.stdout, "isatty", lambda: False)())
    if not terminal:
        with _log_progress(label, columns, sys.stdout) as update:
            yield update
        return
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    cols = [TextColumn(label), BarColumn(), *(_field_column(n, f) for n, f in columns),
            TimeRemainingColumn()]
    with Progress(*cols, transient=transient) as bar:
        task = bar.add_task(label, total=None, **{name: "" for name, _ in columns})
        state: dict = {"completed": 0, "total": None, "fields": {}, "last": None}

        def update(completed: int | None = None, total: int | None = None,
                   **fields: str) -> None:
            done = _record(state, completed, total, fields)
            now = time.monotonic()
            last = state["last"]
            if not done and last is not None and now - last < MIN_REDRAW_INTERVAL:
                return
            state["last"] = now
            bar.update(task, completed=state["completed"], total=state["total"],
                       **state["fields"])

        yield update
