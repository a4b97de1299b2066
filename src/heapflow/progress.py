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
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager

#: Minimum wall-clock time between two redraws (s).
MIN_REDRAW_INTERVAL = 0.25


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


@contextmanager
def progress_bar(enabled: bool, label: str, columns: Sequence[tuple[str, str]] = (), *,
                 transient: bool = False) -> Iterator[Callable[..., None]]:
    """Show a progress bar while the ``with`` block runs; yield its ``update``.

    ``update(completed=None, total=None, **fields)`` sets the number of steps done, the
    total number of steps (None: unknown, the bar pulses) and text fields, each shown by
    the column of the same name. ``label`` is shown before the bar (rich markup allowed);
    ``columns`` are ``(field name, format string)`` pairs, e.g. ``("t", "t = {:>9}")``,
    shown after the bar and before the time remaining. Values given to ``update`` persist
    until changed. Redraws happen at most every 0.25 s, except that an update with
    completed >= total is always drawn. ``transient``: remove the bar when done.
    With ``enabled`` false, ``update`` is a no-op.
    """
    if not enabled:
        yield _noop
        return
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    cols = [TextColumn(label), BarColumn(), *(_field_column(n, f) for n, f in columns),
            TimeRemainingColumn()]
    with Progress(*cols, transient=transient) as bar:
        task = bar.add_task(label, total=None, **{name: "" for name, _ in columns})
        state: dict = {"completed": 0, "total": None, "fields": {}, "last": None}

        def update(completed: int | None = None, total: int | None = None,
                   **fields: str) -> None:
            if completed is not None:
                state["completed"] = completed
            if total is not None:
                state["total"] = total
            state["fields"].update(fields)
            done = state["total"] is not None and state["completed"] >= state["total"]
            now = time.monotonic()
            last = state["last"]
            if not done and last is not None and now - last < MIN_REDRAW_INTERVAL:
                return
            state["last"] = now
            bar.update(task, completed=state["completed"], total=state["total"],
                       **state["fields"])

        yield update
