"""The one progress display of every command: a ``rich.progress`` line on stderr.

It shows a spinner and the current step (``message``) and, once a count is known (``count``), a
bar with done/total and the time left. It is off (every call a no-op, nothing imported) when stderr
is not a terminal or ``CI`` is set, so piped and logged output stays clean. The pipeline knows
nothing of it: it takes the bound methods as plain callbacks, ``progress(text)`` or
``progress(done, total)``.
"""

from __future__ import annotations

import os
import sys


def interactive() -> bool:
    """True when progress is worth drawing: stderr is a terminal and ``CI`` is not set."""
    return sys.stderr.isatty() and not os.environ.get("CI")


class ProgressDisplay:
    """A transient progress line labelled ``label`` (e.g. ``scan``), used as a context manager.

    Example::

        with ProgressDisplay("scan") as progress:
            run_scan(..., progress=progress.count)  # progress.count(done, total)
    """

    def __init__(self, label: str = ""):
        self.label = label
        self._progress = None
        self._task = None
        self._counting = False

    def __enter__(self) -> ProgressDisplay:
        if interactive():
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                SpinnerColumn,
                TextColumn,
                TimeRemainingColumn,
            )

            self._progress = Progress(
                SpinnerColumn(),
                TextColumn("{task.description}"),
                _WhenCounted(BarColumn()),
                _WhenCounted(MofNCompleteColumn()),
                _WhenCounted(TimeRemainingColumn()),
                console=Console(stderr=True),
                transient=True,
            )
            self._progress.__enter__()
            self._task = self._progress.add_task(self.label or "starting", total=None)
        return self

    def __exit__(self, *exc) -> None:
        if self._progress is not None:
            self._progress.__exit__(*exc)

    def message(self, text: str) -> None:
        """Show ``text`` as the current step (after the label, when there is one)."""
        if self._progress is not None:
            self._progress.update(self._task, description=f"{self.label}: {text}" if self.label else text)

    def count(self, done: int, total: int) -> None:
        """``done`` of ``total`` units finished (frames, cells)."""
        if self._progress is None:
            return
        if not self._counting:
            # Restarted at the units already done (a resumed sweep), so the time left counts
            # only this run's pace.
            self._progress.reset(self._task, total=total, completed=done)
            self._counting = True
        self._progress.update(self._task, total=total, completed=done)


class _WhenCounted:
    """A progress column that draws ``column`` only once the task has a total."""

    def __init__(self, column):
        self.column = column
        self.max_refresh = None

    def __call__(self, task):
        from rich.text import Text

        return self.column(task) if task.total is not None else Text("")

    def get_table_column(self):
        return self.column.get_table_column()
