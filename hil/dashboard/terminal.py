"""The dashboard in the terminal: one rich ``Live`` pulling a snapshot ten times a second, and
the ``q`` key.

The dashboard never touches the loop's state: every refresh calls ``source.snapshot()`` (built
on this thread from references the loop swaps atomically) and copies the last minute of
``source.builder.rows``. About once a second it also judges every check on a copy of the record
so far (:mod:`hil.dashboard.live`), here on rich's refresh thread, not on the loop's.
"""

from __future__ import annotations

import contextlib
import math
import os
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable

import numpy as np
from rich.console import Console, RenderableType
from rich.live import Live
from rich.text import Text

from hil.checks import Measurement
from hil.checks.builder import COLUMNS
from hil.dashboard.live import RowColumns, judge_so_far
from hil.dashboard.render import WINDOW_S, view_lines
from hil.dashboard.sched import step_aside
from hil.dashboard.source import DashboardSource, missing_members
from hil.dashboard.text import Frame


def interrupt_main() -> None:
    """Stop ``hil run`` as Ctrl-C does: SIGINT to the main thread (which wakes a blocked wait)."""
    signal.pthread_kill(threading.main_thread().ident, signal.SIGINT)


class Dashboard:
    """The live view of a run (``hil run``) or of a bus (``hil watch``).

    Args:
        console: the terminal's console.
        refresh_per_second: redraws per second (rich's own refresh thread).
        checks_period_s: at most one evaluation of every check per this many seconds.
        window_s: the trend's span.
        on_quit: called when ``q`` is pressed; default: stop ``hil run`` as Ctrl-C does.
        keys: read ``q`` from the terminal (only when standard input is one).
    """

    def __init__(
        self,
        console: Console,
        *,
        refresh_per_second: float = 10.0,
        checks_period_s: float = 1.0,
        window_s: float = WINDOW_S,
        on_quit: Callable[[], None] | None = None,
        keys: bool = True,
    ):
        if not refresh_per_second > 0:
            raise ValueError(f"refresh_per_second must be > 0, got {refresh_per_second}")
        self.console = console
        self.refresh_per_second = refresh_per_second
        self.checks_period_s = checks_period_s
        self.window_s = window_s
        self.on_quit = on_quit or interrupt_main
        self._keys = keys
        self._source: DashboardSource | None = None
        self._live: Live | None = None
        self._columns = RowColumns()
        self._checks: list[Measurement] = []
        self._checks_at = -math.inf
        self._rates: deque[tuple[float, int, int]] = deque()
        self._attached_wall = time.perf_counter()
        self._closed = threading.Event()
        self._key_thread: threading.Thread | None = None
        self._tty_restore: Callable[[], None] | None = None
        self._lock = threading.Lock()
        #: Wall time spent drawing and judging, for the curious (seconds, frames).
        self.busy_s = 0.0
        self.frames = 0

    # -- lifecycle -----------------------------------------------------------------------------

    def attach(self, source: DashboardSource) -> None:
        """Start showing ``source`` (a :class:`~hil.runner.loop.ClosedLoop` or a
        :class:`~hil.observer.BusObserver`).

        Raises:
            TypeError: if ``source`` lacks a member of :class:`DashboardSource`.
        """
        if not isinstance(source, DashboardSource):
            raise TypeError(f"the dashboard cannot show a {type(source).__name__}: it has no "
                            f"{', '.join(missing_members(source))} (see DashboardSource)")
        with self._lock:
            if self._live is not None or self._closed.is_set():
                return
            self._source = source
            self._attached_wall = time.perf_counter()
            self._live = Live(
                console=self.console,
                get_renderable=self.render,
                refresh_per_second=self.refresh_per_second,
                vertical_overflow="crop",
            )
            self._live.start(refresh=True)
            if self._keys:
                self._start_keys()

    def close(self) -> None:
        """Stop the display (one last redraw) and give the terminal back; safe to call twice."""
        with self._lock:
            if self._closed.is_set():
                return
            self._closed.set()
            live, self._live = self._live, None
        try:
            if live is not None:
                self._checks_at = -math.inf  # the last frame shows the checks of the whole run
                live.stop()
        finally:
            if self._key_thread is not None:
                self._key_thread.join(timeout=1.0)
            if self._tty_restore is not None:
                self._tty_restore()
                self._tty_restore = None

    def __enter__(self) -> Dashboard:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- keys ----------------------------------------------------------------------------------

    def _start_keys(self) -> None:
        try:
            import termios
            import tty

            fd = sys.stdin.fileno()
            if not os.isatty(fd):
                return
            saved = termios.tcgetattr(fd)
            tty.setcbreak(fd)  # keys without Enter; Ctrl-C still raises SIGINT
        except (ImportError, OSError, ValueError, AttributeError):
            return

        def restore() -> None:
            with contextlib.suppress(Exception):
                termios.tcsetattr(fd, termios.TCSADRAIN, saved)

        self._tty_restore = restore
        self._key_thread = threading.Thread(target=self._read_keys, args=(fd,), daemon=True,
                                            name="hil-dashboard-keys")
        self._key_thread.start()

    def _read_keys(self, fd: int) -> None:
        import select

        while not self._closed.is_set():
            step_aside()
            try:
                ready, _, _ = select.select([fd], [], [], 0.1)
                if not ready:
                    continue
                data = os.read(fd, 64)
            except (OSError, ValueError):
                return
            if not data:
                return
            if b"q" in data.lower():
                self.on_quit()
                return

    # -- drawing -------------------------------------------------------------------------------

    def render(self) -> RenderableType:
        """The current view (rich calls this on its refresh thread)."""
        step_aside()
        start = time.perf_counter()
        try:
            return self._render()
        finally:
            self.busy_s += time.perf_counter() - start
            self.frames += 1

    def _render(self) -> RenderableType:
        source = self._source
        if source is None:
            return Text("vbs-hil: waiting for the run to start…", style="dim")
        snap = source.snapshot()
        builder = source.builder
        if builder is not None:
            n_window = int(self.window_s / builder.sample_period_s) + 1
            recent = np.asarray(builder.rows[-n_window:], dtype=float).reshape(-1, len(COLUMNS))
        else:
            recent = np.empty((0, len(COLUMNS)))
        now = time.perf_counter()
        self._rates.append((now, snap.frames_sent, snap.frames_received))
        while len(self._rates) > 2 and now - self._rates[0][0] > 1.5:
            self._rates.popleft()
        if builder is not None and now - self._checks_at >= self.checks_period_s:
            columns = self._columns.update(builder.rows)
            if columns.shape[0]:
                self._checks = judge_so_far(builder, columns, source.limits,
                                            rejected=snap.rejected,
                                            has_true_force=source.has_true_force)
            self._checks_at = time.perf_counter()
        width, height = self.console.size
        return Frame(view_lines(
            source, snap, recent, self._checks, width=width, height=height,
            window_s=self.window_s, wall_s=time.perf_counter() - self._attached_wall,
            frame_rates=self._frame_rates()))

    def _frame_rates(self) -> tuple[float, float]:
        if len(self._rates) < 2:
            return 0.0, 0.0
        (w0, s0, r0), (w1, s1, r1) = self._rates[0], self._rates[-1]
        span = w1 - w0
        return ((s1 - s0) / span, (r1 - r0) / span) if span > 0 else (0.0, 0.0)
