"""A study's progress: a rich bar on a terminal, a plain line now and then in a pipe."""

from __future__ import annotations

import time

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from hil.study.engine import CaseResult


class StudyProgress:
    """Counts finished cases and failures; shows them as they come.

    Args:
        total: the cases of the study, ``done`` of them already finished (a resumed table).
        failed: how many of those did not pass.
        console: where to show it; a terminal gets a live bar, anything else a line every
            ``interval_s`` seconds and one at the end.
    """

    def __init__(self, total: int, *, done: int = 0, failed: int = 0,
                 console: Console | None = None, interval_s: float = 5.0,
                 label: str = "study"):
        self.total, self.done, self.failed = total, done, failed
        self.console = console or Console(stderr=True)
        self.interval_s = interval_s
        self.label = label
        self._start = time.monotonic()
        self._start_done = done
        self._last_line = self._start
        self._bar: Progress | None = None
        self._task = None

    def __enter__(self) -> StudyProgress:
        if self.console.is_terminal:
            self._bar = Progress(
                TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                TextColumn("[red]{task.fields[failed]} not passed"),
                TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(),
                console=self.console, transient=False)
            self._bar.__enter__()
            self._task = self._bar.add_task(self.label, total=self.total, completed=self.done,
                                            failed=self.failed)
        else:
            self._line(first=True)
        return self

    def update(self, result: CaseResult) -> None:
        """One more case finished."""
        self.done += 1
        self.failed += not result.passed
        if self._bar is not None:
            self._bar.update(self._task, completed=self.done, failed=self.failed)
        elif time.monotonic() - self._last_line >= self.interval_s:
            self._line()

    def eta_s(self) -> float | None:
        """Seconds left at this session's rate, None before the first case."""
        ran = self.done - self._start_done
        if ran <= 0:
            return None
        return (time.monotonic() - self._start) / ran * (self.total - self.done)

    def _line(self, first: bool = False) -> None:
        self._last_line = time.monotonic()
        eta = self.eta_s()
        elapsed = self._last_line - self._start
        pct = 100.0 * self.done / self.total if self.total else 100.0
        self.console.print(
            f"{self.label}: {self.done}/{self.total} cases ({pct:.0f} %), {self.failed} not "
            f"passed, {elapsed:.0f} s" + ("" if first or eta is None else f", ETA {eta:.0f} s"),
            highlight=False, soft_wrap=True)

    def __exit__(self, *exc: object) -> None:
        if self._bar is not None:
            self._bar.__exit__(None, None, None)
        else:
            self._line()
