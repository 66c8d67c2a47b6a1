"""The live terminal dashboard: one rich ``Live`` pulling a snapshot of the loop ten times a second.

The dashboard never touches the loop's state: every refresh calls ``source.snapshot()`` (built
on this thread from references the loop swaps atomically) and copies the last minute of
``source.builder.rows``. About once a second it also judges every check on a copy of the record so
far, here on rich's refresh thread, not on the loop's. The rows already copied are kept as numpy
columns, so each evaluation converts only the rows that are new.

It shares the loop's interpreter, so every millisecond it draws is one the loop may wait for the
GIL: the view is drawn as lines of styled runs (boxes included) handed to rich as ready segments,
not as nested tables and panels that rich would measure and lay out again on every frame (17 ms a
frame that way, about 2 ms this way).

The source is a :class:`hil.runner.loop.ClosedLoop` (``hil run``) or a
:class:`hil.observer.BusObserver` (``hil watch``: a bus someone else drives, no true force).

Keys (when standard input is a terminal): ``q`` quits: it stops ``hil run`` as Ctrl-C does (the
files keep everything recorded) and ends ``hil watch``.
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
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from rich.console import Console, ConsoleOptions, RenderableType, RenderResult
from rich.live import Live
from rich.segment import Segment
from rich.style import Style
from rich.text import Text

from hil.checks import DEFAULT_LIMITS, Measurement, Outcome, RunRecord
from hil.checks.builder import BOOL_COLUMNS, COLUMNS
from hil.recorded import judge_record

WINDOW_S = 60.0
SIDE_WIDTH = 50
_I = {name: i for i, name in enumerate(COLUMNS)}
_BOOL_INDEX = [i for i, name in enumerate(COLUMNS) if name in BOOL_COLUMNS]
_BAND = "on grey23"

OUTCOME_STYLE = {Outcome.PASS: "green", Outcome.FAIL: "bold red", Outcome.INFO: "dim"}


_STYLES: dict[str, Style | None] = {"": None}


def _style(name: str) -> Style | None:
    style = _STYLES.get(name, False)
    if style is False:
        style = _STYLES[name] = Style.parse(name)
    return style


class Line:
    """One line of the view: runs of ``(text, style)``, every character one cell wide.

    A much smaller thing than :class:`rich.text.Text`: no wrapping, no spans to merge, no
    measuring. The view is made of these and handed to rich as ready segments (:class:`Frame`).
    """

    __slots__ = ("parts",)

    def __init__(self, text: str = "", style: str = ""):
        self.parts: list[tuple[str, str]] = [(text, style)] if text else []

    @classmethod
    def assemble(cls, *parts: Line | str | tuple[str, str]) -> Line:
        line = cls()
        for part in parts:
            if isinstance(part, Line):
                line.parts.extend(part.parts)
            elif isinstance(part, tuple):
                line.append(*part)
            else:
                line.append(part)
        return line

    def append(self, text: str, style: str | None = "") -> None:
        if text:
            self.parts.append((text, style or ""))

    def append_text(self, other: Line) -> None:
        self.parts.extend(other.parts)

    @property
    def cell_len(self) -> int:
        return sum(len(text) for text, _ in self.parts)

    @property
    def plain(self) -> str:
        return "".join(text for text, _ in self.parts)

    def copy(self) -> Line:
        line = Line()
        line.parts = list(self.parts)
        return line

    def truncate(self, width: int, *, overflow: str = "crop", pad: bool = False) -> None:
        """Cut to ``width`` cells (an ellipsis shows the cut), or pad with spaces."""
        out: list[tuple[str, str]] = []
        used = 0
        cut = False
        for text, style in self.parts:
            if used + len(text) <= width:
                out.append((text, style))
                used += len(text)
                continue
            cut = True
            if width - used > 0:
                out.append((text[: width - used], style))
                used = width
            break
        if cut and overflow == "ellipsis" and out:
            text, style = out[-1]
            out[-1] = (text[:-1] + "…", style)
        if pad and used < width:
            out.append((" " * (width - used), ""))
        self.parts = out


class Frame:
    """The whole view, rendered by rich as segments, cropped to the console's width."""

    def __init__(self, lines: list[Line]):
        self.lines = lines

    @property
    def plain(self) -> str:
        return "\n".join(line.plain for line in self.lines)

    def __rich_console__(self, console: Console, options: ConsoleOptions) -> RenderResult:
        width = options.max_width
        new_line = Segment.line()
        for line in self.lines:
            if line.cell_len > width:
                line = line.copy()
                line.truncate(width)
            for text, style in line.parts:
                yield Segment(text, _style(style))
            yield new_line


def step_aside() -> None:
    """Keep the calling (dashboard) thread out of a real-time loop's way.

    For a real-time run ``hil run`` gives every thread of the process the same SCHED_FIFO
    priority (they share one GIL: a thread at a lower priority, preempted while it holds the GIL,
    would stall the loop) and pins the loop to a core. At equal FIFO priority a dashboard drawing
    on that core would keep it until the frame is done, so a FIFO dashboard thread moves to the
    other cores; on one of those it only ever holds the GIL for the switch interval. The priority
    stays as ``hil run`` set it, for the reason above.

    In simulated time (not FIFO) the thread stays where it was started: ``hil run`` puts the loop
    and the stub on one core, and a dashboard beside them there costs the loop less than one
    pulling the GIL across cores (measured: ~4 % against ~8 % longer runs). Cheap enough to call
    on every frame.
    """
    if not hasattr(os, "sched_getscheduler"):
        return
    with contextlib.suppress(OSError, AttributeError):
        if os.sched_getscheduler(0) != os.SCHED_FIFO:
            return
        loop_cpus = os.sched_getaffinity(threading.main_thread().native_id)
        others = set(range(os.cpu_count() or 1)) - loop_cpus
        if others and os.sched_getaffinity(0) != others:
            os.sched_setaffinity(0, others)


def interrupt_main() -> None:
    """Stop ``hil run`` as Ctrl-C does: SIGINT to the main thread (which wakes a blocked wait)."""
    signal.pthread_kill(threading.main_thread().ident, signal.SIGINT)


class _Columns:
    """The rows copied so far as numpy columns; grows by the new rows only."""

    def __init__(self) -> None:
        self.rows_id: int | None = None
        self.n = 0
        self.data = np.empty((0, len(COLUMNS)))

    def update(self, rows: list) -> np.ndarray:
        if id(rows) != self.rows_id:
            self.rows_id, self.n, self.data = id(rows), 0, np.empty((1024, len(COLUMNS)))
        end = len(rows)
        if end > self.n:
            new = np.asarray(rows[self.n:end], dtype=float)
            if end > self.data.shape[0]:
                grown = np.empty((max(end, 2 * self.data.shape[0]), len(COLUMNS)))
                grown[: self.n] = self.data[: self.n]
                self.data = grown
            self.data[self.n:end] = new
            self.n = end
        return self.data[: self.n]


def record_from(builder: Any, columns: np.ndarray) -> RunRecord:
    """A :class:`RunRecord` of the rows in ``columns`` and copies of the builder's event lists."""
    arrays = {}
    for i, name in enumerate(COLUMNS):
        col = columns[:, i]
        arrays[name] = col.astype(bool) if i in _BOOL_INDEX else col.copy()
    events = list(builder.valve_events)
    n = columns.shape[0]
    period = builder.sample_period_s
    final_air = float(columns[-1, _I["cylinder_air_kg"]]) if n else builder.initial_cylinder_air_kg
    return RunRecord(
        clock=builder.clock,
        sample_period_s=period,
        duration_s=float(columns[-1, _I["t_s"]]) + period if n else 0.0,
        **arrays,
        valve_t_s=np.asarray([e[0] for e in events], dtype=float),
        valve_fill=np.asarray([e[1] for e in events], dtype=bool),
        valve_vent=np.asarray([e[2] for e in events], dtype=bool),
        heartbeat_t_s=np.asarray(list(builder.heartbeats), dtype=float),
        initial_cylinder_air_kg=builder.initial_cylinder_air_kg,
        final_cylinder_air_kg=final_air,
        initial_buoyancy_lbf=builder.initial_buoyancy_lbf,
        counter_mismatches=builder.counter_mismatches,
        controller_failures=list(builder.controller_failures),
    )


def _fmt(value: float | None, spec: str = ".2f") -> str:
    if value is None or not math.isfinite(value):
        return "n/a"
    return f"{value:{spec}}"


def _limit_bound(limits: dict[str, float], name: str) -> float:
    if name in limits:
        return float(limits[name])
    limit = DEFAULT_LIMITS.get(name)
    return limit.bound if limit is not None else math.nan


def _styled_line(chars: list[str], styles: list[str]) -> Line:
    """One line from per-cell characters and styles, as runs of equal style."""
    line = Line()
    start = 0
    for x in range(1, len(chars) + 1):
        if x == len(chars) or styles[x] != styles[start]:
            line.append("".join(chars[start:x]), style=styles[start] or None)
            start = x
    return line


def trend_lines(
    rows: Sequence[tuple] | np.ndarray,
    width: int,
    height: int,
    *,
    window_s: float = WINDOW_S,
    has_true_force: bool = True,
) -> list[Line]:
    """A text plot of the last ``window_s`` seconds: force against the setpoint band, then the
    valve states beneath (the paper's Figs. 9-12, live). Each column is ``window_s / width``
    seconds; ``height + 5`` lines, ``width`` cells wide."""
    label_w = 8
    plot_w = max(10, width - label_w)
    data = np.asarray(rows, dtype=float).reshape(-1, len(COLUMNS))
    if data.shape[0] == 0:
        return [Line(" " * label_w + "waiting for the first sample…", style="dim")] + [
            Line("") for _ in range(height + 4)]
    t = data[:, _I["t_s"]]
    t_end = float(t[-1])
    keep = t > t_end - window_s
    data, t = data[keep], t[keep]
    col = np.clip(((t - (t_end - window_s)) / window_s * plot_w).astype(int), 0, plot_w - 1)
    sp, db = data[:, _I["setpoint_lbf"]], data[:, _I["deadband_lbf"]]
    true, meas, est = (data[:, _I[n]] for n in
                       ("force_true_lbf", "force_measured_lbf", "estimate_lbf"))
    values = np.concatenate([sp - db, sp + db, true, meas, est])
    values = values[np.isfinite(values)]
    lo, hi = (float(values.min()), float(values.max())) if values.size else (0.0, 1.0)
    if hi - lo < 4.0:
        mid = (hi + lo) / 2
        lo, hi = mid - 2.0, mid + 2.0
    pad = 0.04 * (hi - lo)
    lo, hi = lo - pad, hi + pad

    def row_of(v: np.ndarray) -> np.ndarray:
        return np.clip(((hi - v) / (hi - lo) * height).astype(int), 0, height - 1)

    last = np.full(plot_w, -1)
    np.maximum.at(last, col, np.arange(col.size))
    present = last >= 0
    at = np.maximum(last, 0)

    def mean_per_col(x: np.ndarray) -> np.ndarray:
        ok = np.isfinite(x)
        count = np.bincount(col[ok], minlength=plot_w)
        total = np.bincount(col[ok], weights=x[ok], minlength=plot_w)
        return np.where(count > 0, total / np.maximum(count, 1), np.nan)

    chars = [[" "] * plot_w for _ in range(height)]
    styles = [[""] * plot_w for _ in range(height)]
    y_mid = hi - (np.arange(height) + 0.5) * (hi - lo) / height
    band_lo, band_hi, setp = (sp - db)[at], (sp + db)[at], sp[at]
    in_band = (y_mid[:, None] >= band_lo[None, :]) & (y_mid[:, None] <= band_hi[None, :])
    in_band &= present[None, :] & np.isfinite(band_lo)[None, :]
    for r, x in zip(*np.nonzero(in_band), strict=True):
        styles[r][x] = _BAND
    ok = present & np.isfinite(setp)
    for x, r in zip(np.flatnonzero(ok), row_of(setp[ok]), strict=True):
        chars[r][x] = "┄"
        styles[r][x] = "grey62 " + _BAND

    def put(x: int, r: int, ch: str, style: str) -> None:
        chars[r][x] = ch
        styles[r][x] = style + (" " + _BAND if styles[r][x].endswith(_BAND) else "")

    ok_m = np.isfinite(meas)
    if ok_m.any():
        m_lo = np.full(plot_w, np.inf)
        m_hi = np.full(plot_w, -np.inf)
        np.minimum.at(m_lo, col[ok_m], meas[ok_m])
        np.maximum.at(m_hi, col[ok_m], meas[ok_m])
        has = np.isfinite(m_lo)
        for x, top, bottom in zip(np.flatnonzero(has), row_of(m_hi[has]), row_of(m_lo[has]),
                                  strict=True):
            for r in range(top, bottom + 1):
                put(x, r, "│", "grey50")
    est_c, true_c = mean_per_col(est), mean_per_col(true)
    est_x = np.flatnonzero(np.isfinite(est_c))
    est_r = dict(zip(est_x.tolist(), row_of(est_c[est_x]).tolist(), strict=True))
    for x, r in est_r.items():
        put(x, r, "•", "bold bright_cyan")
    true_x = np.flatnonzero(np.isfinite(true_c))
    for x, r in zip(true_x.tolist(), row_of(true_c[true_x]).tolist(), strict=True):
        both = est_r.get(x) == r
        put(x, r, "◉" if both else "●", "bold bright_white" if both else "bold green")
    labels = {0: hi, height // 2: (hi + lo) / 2, height - 1: lo}
    lines: list[Line] = []
    for r in range(height):
        line = Line()
        line.append(f"{labels[r]:6.1f} ┤" if r in labels else "       │", style="dim")
        line.append_text(_styled_line(chars[r], styles[r]))
        lines.append(line)
    lines.append(Line("       └" + "─" * plot_w, style="dim"))
    ticks = [" "] * plot_w
    right = f"t={t_end:.0f} s"
    for pos, text in ((0, f"-{window_s:.0f} s"), (plot_w // 2 - 3, f"-{window_s / 2:.0f} s"),
                      (plot_w - len(right), right)):
        for i, ch in enumerate(text):
            if 0 <= pos + i < plot_w:
                ticks[pos + i] = ch
    lines.append(Line(" " * label_w + "".join(ticks), style="dim"))
    for name, index, on_style in (("fill", _I["fill"], "green"), ("vent", _I["vent"], "red")):
        opened = np.zeros(plot_w, dtype=bool)
        np.logical_or.at(opened, col, data[:, index] > 0.5)
        cells = np.where(~present, " ", np.where(opened, "█", "─")).tolist()
        cell_styles = np.where(~present, "", np.where(opened, on_style, "grey35")).tolist()
        line = Line.assemble((f"  {name} ", "bold"), ("│", "dim"))
        line.append_text(_styled_line(cells, cell_styles))
        lines.append(line)
    legend = Line("        ")
    if has_true_force:
        legend.append("● true ", style="bold green")
    else:
        legend.append("no true force ", style="yellow")
    legend.append("• estimate ", style="bold bright_cyan")
    legend.append("│ measured ", style="grey50")
    legend.append("  ", style=_BAND)
    legend.append(" band ", style="dim")
    legend.append("█", style="green")
    legend.append(" fill ", style="dim")
    legend.append("█", style="red")
    legend.append(" vent open", style="dim")
    lines.append(legend)
    return lines


def _box(title: str, lines: list[Line], width: int, style: str, *, pad: int = 1) -> list[Line]:
    """``lines`` inside a rounded box ``width`` cells wide, with ``title`` in the top edge."""
    inner = width - 2 - 2 * pad
    title = f" {title} "[: max(0, width - 4)]
    top = Line.assemble(("╭─", style), (title, style), ("─" * (width - 3 - len(title)) + "╮",
                                                          style))
    out = [top]
    space = " " * pad
    for line in lines:
        body = line.copy()
        body.truncate(inner, overflow="ellipsis", pad=True)
        out.append(Line.assemble(("│", style), space, body, space, ("│", style)))
    out.append(Line("╰" + "─" * (width - 2) + "╯", style=style))
    return out


def _side_by_side(left: list[Line], right: list[Line], left_w: int, gap: int = 1) -> list[Line]:
    out = []
    for i in range(max(len(left), len(right))):
        line = left[i].copy() if i < len(left) else Line(" " * left_w)
        line.truncate(left_w, pad=True)
        line.append(" " * gap)
        if i < len(right):
            line.append_text(right[i])
        out.append(line)
    return out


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
        self._source: Any = None
        self._live: Live | None = None
        self._columns = _Columns()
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

    def attach(self, loop: Any) -> None:
        """Start showing ``loop`` (anything with ``snapshot()`` and a ``builder``)."""
        with self._lock:
            if self._live is not None or self._closed.is_set():
                return
            self._source = loop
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

    # -- the view ------------------------------------------------------------------------------

    def _limits(self) -> dict[str, float]:
        source = self._source
        limits = getattr(source, "limits", None)
        if limits is None and hasattr(source, "scenario"):
            limits = source.scenario.limit_overrides()
        return dict(limits or {})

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
        builder = getattr(source, "builder", None)
        rows = builder.rows if builder is not None else []
        n_window = int(self.window_s / getattr(builder, "sample_period_s", 0.1)) + 1
        recent = np.asarray(rows[-n_window:], dtype=float).reshape(-1, len(COLUMNS))
        now = time.perf_counter()
        self._rates.append((now, snap.frames_sent, snap.frames_received))
        while len(self._rates) > 2 and now - self._rates[0][0] > 1.5:
            self._rates.popleft()
        if builder is not None and now - self._checks_at >= self.checks_period_s:
            self._evaluate(builder, snap)
            self._checks_at = time.perf_counter()
        width, height = self.console.size
        has_true = getattr(source, "has_true_force", True)
        side_w = min(SIDE_WIDTH, max(30, width // 2))
        trend_w = max(30, width - side_w - 1)
        trend_h = max(5, min(16, height - 25))
        trend = _box(f"trend: the last {self.window_s:.0f} s", trend_lines(
            recent, trend_w - 3, trend_h, window_s=self.window_s, has_true_force=has_true),
            trend_w, "blue", pad=0)
        side = _box("now", self._side(snap, recent, builder, has_true), side_w, "blue")
        lines = self._header(snap, has_true, width)
        lines += _side_by_side(trend, side, trend_w)
        lines += self._checks_box(width)
        return Frame(lines)

    def _header(self, snap, has_true: bool, width: int) -> list[Line]:
        source = self._source
        scenario = getattr(source, "scenario", None)
        options = getattr(source, "options", None)
        if scenario is not None:
            clock = "fast (simulated time)" if getattr(options, "fast", True) else "real time"
            what = (f"{scenario.name} · deadband ±{getattr(source, 'deadband_lbf', math.nan):g}"
                    f" lbf · {clock}")
        else:
            what = f"watching {getattr(source, 'description', 'the bus')}"
        wall = time.perf_counter() - self._attached_wall
        head = Line.assemble(("vbs-hil ", "bold"), (what, "cyan"), " ")
        if snap.duration_s:
            fraction = min(max(snap.t_s / snap.duration_s, 0.0), 1.0)
            speed = f" ×{snap.t_s / wall:,.0f}" if wall > 0.5 and snap.t_s > 0 else ""
            clock_text = Line.assemble(
                (f" t {snap.t_s:7.1f} / {snap.duration_s:.1f} s ", "bold"), f"{fraction:4.0%} ",
                (f"wall {wall:5.1f} s{speed}", "dim"))
            bar_w = max(5, width - head.cell_len - clock_text.cell_len)
            done = round(fraction * bar_w)
            head.append("━" * done, style="bright_magenta" if fraction < 1 else "green")
            head.append("─" * (bar_w - done), style="grey30")
            head.append_text(clock_text)
        else:
            head.append_text(Line.assemble((f"t {snap.t_s:7.1f} s", "bold"),
                                           (" since the first frame", "dim")))
        notes = Line("q or Ctrl-C stops", style="dim")
        failures = list(getattr(getattr(source, "builder", None), "controller_failures", []))
        if failures:
            t, how = failures[0]
            notes = Line(f"controller failure at t = {t:.1f} s: {how}", style="bold red")
        elif not has_true:
            notes = Line("no true force on the bus: stability and gas need the bench's plant; "
                         "q or Ctrl-C stops", style="yellow")
        return [head, notes]

    def _side(self, snap, recent: np.ndarray, builder, has_true: bool) -> list[Line]:
        limits = self._limits()
        out: list[Line] = []

        def row(label: str, *parts: Any) -> None:
            out.append(Line.assemble((f"{label:<7}", "bold"), *parts))

        sp, db = snap.setpoint_lbf, snap.deadband_lbf
        row("force", f"setpoint {_fmt(sp)} ± {_fmt(db, 'g')} lbf")
        if has_true:
            true = snap.force_true_lbf
            inside = math.isfinite(true) and math.isfinite(sp) and abs(true - sp) <= db
            row("", f"true     {_fmt(true, '7.2f')}",
                ("  in band" if inside else "  out of band", "green" if inside else "yellow")
                if math.isfinite(true) else "",
                ("  OFF BOTTOM", "bold red") if snap.off_bottom else "")
        else:
            row("", ("true         n/a (not on the bus)", "dim"))
        row("", f"measured {_fmt(snap.force_measured_lbf, '7.2f')}")
        err = snap.estimate_lbf - sp if math.isfinite(sp) else math.nan
        row("", f"estimate {_fmt(snap.estimate_lbf, '7.2f')}  error {_fmt(err, '+.2f')}")
        bound = _limit_bound(limits, "valves.max_opens_per_min")
        fill_min, vent_min = self._opens_last_minute(builder, snap.t_s)
        for name, is_open, opens, per_min, style in (
                ("fill", snap.fill, snap.fill_opens, fill_min, "green"),
                ("vent", snap.vent, snap.vent_opens, vent_min, "red")):
            row("valves" if name == "fill" else "", f"{name} ",
                ("OPEN  " if is_open else "closed", f"bold {style}" if is_open else "dim"),
                f" {opens:4d} opens  ",
                (f"{per_min}/min", "bold red" if per_min > bound else ""),
                (f" (≤ {bound:g})", "dim"))
        if has_true and math.isfinite(snap.cylinder_fraction):
            initial = getattr(builder, "initial_cylinder_air_kg", math.nan)
            left = initial * snap.cylinder_fraction * 1e3
            row("gas", f"used {snap.air_used_g:.1f} g, left {left:,.0f} g "
                f"({snap.cylinder_fraction:.1%})")
        else:
            row("gas", ("n/a: the cylinder is not on the bus", "dim"))
        latency = recent[:, _I["latency_s"]]
        latency = latency[np.isfinite(latency)]
        p99 = float(np.percentile(latency, 99)) * 1e3 if latency.size else math.nan
        sched = recent[:, _I["schedule_error_s"]]
        sched = np.abs(sched[np.isfinite(sched)])
        s99 = float(np.percentile(sched, 99)) * 1e6 if sched.size else math.nan
        lat_bound = _limit_bound(limits, "timing.response_latency_p99_ms")
        sched_bound = _limit_bound(limits, "timing.bench_schedule_error_p99_us")
        row("timing", f"reply latency p99 {_fmt(p99, '6.2f')} ms", (f" (≤ {lat_bound:g})",
                                                                     "dim"))
        clock = getattr(builder, "clock", "")
        own = "bench schedule" if clock != "bus" else "LoadCell jitter"
        row("", f"{own} p99 {_fmt(s99, '.0f')} µs",
            (" (simulated)" if clock == "fast" else f" (≤ {sched_bound:g})", "dim"))
        row("", (f"missed replies {snap.missed_replies}",
                 "bold red" if snap.missed_replies else ""))
        tx_rate, rx_rate = self._frame_rates()
        rejected = sum(snap.rejected.values())
        bus_errors = snap.rejected.get("bus_errors", 0)
        row("bus", f"frames/s  tx {tx_rate:6,.0f}  rx {rx_rate:6,.0f}")
        row("", (f"rejected {rejected}", "bold red" if rejected else ""),
            f"  error frames {snap.rejected.get('error_frame', 0)}",
            (f"  bus errors {bus_errors}", "bold red") if bus_errors else "")
        controller_rejected = getattr(self._source, "controller_rejected", None)
        row("", (f"controller {snap.controller_state}",
                 "green" if snap.controller_state == "RUN" else "yellow"),
            (f"  it rejected {sum(controller_rejected.values())}", "dim")
            if controller_rejected else "")
        return out

    def _opens_last_minute(self, builder, now_s: float) -> tuple[int, int]:
        if builder is None:
            return 0, 0
        events = builder.valve_events
        start = now_s - 60.0
        fill = vent = 0
        i = len(events) - 1
        while i >= 0 and events[i][0] > start:
            prev = events[i - 1] if i > 0 else (0.0, False, False)
            fill += bool(events[i][1] and not prev[1])
            vent += bool(events[i][2] and not prev[2])
            i -= 1
        return fill, vent

    def _frame_rates(self) -> tuple[float, float]:
        if len(self._rates) < 2:
            return 0.0, 0.0
        (w0, s0, r0), (w1, s1, r1) = self._rates[0], self._rates[-1]
        span = w1 - w0
        return ((s1 - s0) / span, (r1 - r0) / span) if span > 0 else (0.0, 0.0)

    def _evaluate(self, builder, snap) -> None:
        columns = self._columns.update(builder.rows)
        if columns.shape[0] == 0:
            return
        record = record_from(builder, columns)
        try:
            self._checks = judge_record(
                record, self._limits(), rejected=snap.rejected,
                has_true_force=getattr(self._source, "has_true_force", True))
        except Exception as error:  # a partial record a check cannot judge yet
            self._checks = [Measurement("dashboard", math.nan, "", None, Outcome.INFO,
                                        detail=f"checks not available yet: {error}")]

    def _checks_box(self, width: int) -> list[Line]:
        has_true = getattr(self._source, "has_true_force", True)
        checks = [m for m in self._checks if not (m.name.startswith("estimate.") and has_true)]
        half = (len(checks) + 1) // 2
        cell_w = (width - 4 - 2) // 2
        value_w, limit_w = 9, 7
        name_w = max(10, cell_w - value_w - limit_w - 4 - 3)
        lines = []
        for i in range(half):
            line = Line()
            for j, m in enumerate((checks[i], checks[i + half] if i + half < len(checks)
                                   else None)):
                cell = Line()
                if m is not None:
                    name = m.name if len(m.name) <= name_w else m.name[: name_w - 1] + "…"
                    cell.append(f"{name:<{name_w}} ")
                    if math.isnan(m.value) and m.outcome is Outcome.INFO and m.detail:
                        cell.append(f"{'not judged':>{value_w + 1 + limit_w}}", style="dim")
                    else:
                        cell.append(f"{compact(m.value, m.unit, value_w):>{value_w}} ")
                        cell.append(f"{str(m.limit or ''):<{limit_w}} ", style="dim")  # noqa: RUF010
                        cell.append({"pass": "pass", "fail": "FAIL", "info": "info"}[
                            m.outcome.value], style=OUTCOME_STYLE[m.outcome])
                cell.truncate(cell_w, pad=True)
                if j:
                    line.append("  ")
                line.append_text(cell)
            lines.append(line)
        failed = sum(m.outcome is Outcome.FAIL for m in checks)
        if failed:
            title = f"checks, live on the record so far: {failed} failing"
        elif checks:
            title = "checks, live on the record so far: all passing"
        else:
            title = "checks: waiting for samples"
        return _box(title, lines or [Line("")], width, "red" if failed else "green")


def compact(value: float, unit: str, width: int = 9) -> str:
    """``value unit`` in at most ``width`` cells where it can be (fewer digits, then none)."""
    if not math.isfinite(value):
        return "n/a"
    unit = {"count": "", "ratio": ""}.get(unit, unit)
    suffix = f" {unit}" if unit else ""
    text = ""
    for spec in (".4g", ".3g", ".2g", ".1g", ".0f"):
        text = f"{value:{spec}}{suffix}"
        if len(text) <= width and "e" not in text:
            return text
    return text
