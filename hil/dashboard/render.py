"""The dashboard's view, drawn from plain data: a snapshot, the recent rows and the live checks.

Pure: :func:`view_lines` reads its source's attributes (declared by
:class:`~hil.dashboard.source.DashboardSource`) and returns lines; it writes nothing and starts
nothing. The terminal (:mod:`hil.dashboard.terminal`) decides when to draw and hands rich the
lines. Figures that a check judges (reply latency, the bench's schedule error) are the live
checks' own measurements, and every bound shown is the check's limit
(:func:`hil.checks.resolve_limits`), so the view cannot drift from the verdict.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from hil.checks import (
    BENCH_SELF_CHECK,
    DEFAULT_LIMITS,
    JUDGED_HOLD_CHECK,
    Limit,
    Measurement,
    Outcome,
    resolve_limits,
)
from hil.checks.builder import COLUMNS, RecordBuilder
from hil.dashboard.source import DashboardSource, Snapshot
from hil.dashboard.text import Line, box, side_by_side, styled_line
from hil.errors import ConfigError

WINDOW_S = 60.0
SIDE_WIDTH = 50
_I = {name: i for i, name in enumerate(COLUMNS)}
_BAND = "on grey23"
LATENCY_CHECK = "timing.response_latency_p99_ms"
OPENS_CHECK = "valves.max_opens_per_min"

OUTCOME_STYLE = {Outcome.PASS: "green", Outcome.FAIL: "bold red", Outcome.INFO: "dim"}


def view_lines(
    source: DashboardSource,
    snap: Snapshot,
    recent: np.ndarray,
    checks: Sequence[Measurement],
    *,
    width: int,
    height: int,
    window_s: float = WINDOW_S,
    wall_s: float = 0.0,
    frame_rates: tuple[float, float] = (0.0, 0.0),
) -> list[Line]:
    """The whole view, ``width`` cells wide: a title, the trend with the figures beside it, and
    the checks.

    Args:
        source: what is shown (its attributes; its builder for the valve events).
        snap: the source's latest snapshot.
        recent: the last ``window_s`` seconds of rows, one column per :data:`COLUMNS` name.
        checks: the live checks of the record so far (empty before the first evaluation).
        width, height: the terminal's size in cells.
        wall_s: wall time since the view was attached.
        frame_rates: frames a second sent and received, as the terminal measured them.
    """
    has_true = source.has_true_force
    side_w = min(SIDE_WIDTH, max(30, width // 2))
    trend_w = max(30, width - side_w - 1)
    trend_h = max(5, min(16, height - 25))
    trend = box(f"trend: the last {window_s:.0f} s", trend_lines(
        recent, trend_w - 3, trend_h, window_s=window_s, has_true_force=has_true),
        trend_w, "blue", pad=0)
    figures = side_lines(source, snap, checks, frame_rates)
    side = box("now", figures, side_w, "blue")
    lines = header_lines(source, snap, width, wall_s)
    lines += side_by_side(trend, side, trend_w)
    lines += checks_box(checks, width, has_true_force=has_true)
    if width >= MIN_WIDTH and len(lines) <= height:
        return lines
    return small_lines(source, snap, figures, checks, width=width, height=height,
                       wall_s=wall_s, needs=(max(MIN_WIDTH, width), len(lines)))


#: Narrower than this, the checks' names no longer fit two columns: the compact view instead.
MIN_WIDTH = 100


def small_lines(
    source: DashboardSource,
    snap: Snapshot,
    figures: list[Line],
    checks: Sequence[Measurement],
    *,
    width: int,
    height: int,
    wall_s: float,
    needs: tuple[int, int],
) -> list[Line]:
    """The view for a terminal too small for the full one (80x24, say): it says so, then the
    figures, then the checks that fail or are not judged by their whole names, and how many
    pass. A failing check is never the one cut off: the figures give way first."""
    has_true = source.has_true_force
    shown = [m for m in checks if not (m.name.startswith("estimate.") and has_true)]
    failing = [m for m in shown if m.outcome is Outcome.FAIL]
    unjudged = [m for m in shown if _not_judged(m)]
    passing = sum(m.outcome is Outcome.PASS for m in shown)
    head = header_lines(source, snap, width, wall_s)[:1]
    note = Line(f"too small ({width}x{height}; the dashboard needs {needs[0]}x{needs[1]}): "
                "figures and failing checks only", style="yellow")
    summary = Line.assemble(
        ("checks ", "bold"),
        (f"{len(failing)} failing", "bold red" if failing else "green"),
        f", {passing} passing",
        (f", {len(unjudged)} not judged", "yellow") if unjudged else "",
        "" if shown else (" (waiting for samples)", "dim"))
    check_rows = []
    for m in failing:
        check_rows.append(Line.assemble(("  FAIL ", "bold red"), m.name,
                                        (f"  {compact(m.value, m.unit)}", ""),
                                        (f" ({m.limit})" if m.limit else "", "dim")))
    if unjudged:
        check_rows.append(Line("  not judged: " + ", ".join(m.name for m in unjudged),
                               style="dim"))
    room = max(0, height - len(head) - 1 - 1 - len(check_rows))
    lines = [*head, note, *figures[:room], summary, *check_rows]
    for line in lines:
        if line.cell_len > width:
            line.truncate(width)
    return lines[:height] if height > 0 else lines


def header_lines(source: DashboardSource, snap: Snapshot, width: int, wall_s: float) -> list[Line]:
    """The title with the run's progress, and a line of notes (a controller failure first)."""
    scenario = source.scenario
    if scenario is not None:
        fast = source.options is None or source.options.fast
        clock = "fast (simulated time)" if fast else "real time"
        what = f"{scenario.name} · deadband ±{source.deadband_lbf:g} lbf · {clock}"
    else:
        what = f"watching {source.description}"
    head = Line.assemble(("vbs-hil ", "bold"), (what, "cyan"), " ")
    if snap.duration_s:
        fraction = min(max(snap.t_s / snap.duration_s, 0.0), 1.0)
        speed = f" ×{snap.t_s / wall_s:,.0f}" if wall_s > 0.5 and snap.t_s > 0 else ""
        clock_text = Line.assemble(
            (f" t {snap.t_s:7.1f} / {snap.duration_s:.1f} s ", "bold"), f"{fraction:4.0%} ",
            (f"wall {wall_s:5.1f} s{speed}", "dim"))
        bar_w = max(5, width - head.cell_len - clock_text.cell_len)
        done = round(fraction * bar_w)
        head.append("━" * done, style="bright_magenta" if fraction < 1 else "green")
        head.append("─" * (bar_w - done), style="grey30")
        head.append_text(clock_text)
    else:
        head.append_text(Line.assemble((f"t {snap.t_s:7.1f} s", "bold"),
                                       (" since the first frame", "dim")))
    notes = Line("q or Ctrl-C stops", style="dim")
    failures = list(source.builder.controller_failures) if source.builder is not None else []
    if failures:
        t, how = failures[0]
        notes = Line(f"controller failure at t = {t:.1f} s: {how}", style="bold red")
    elif not source.has_true_force:
        notes = Line("no true force on the bus: stability and gas need the bench's plant; "
                     "q or Ctrl-C stops", style="yellow")
    return [head, notes]


def side_lines(
    source: DashboardSource,
    snap: Snapshot,
    checks: Sequence[Measurement],
    frame_rates: tuple[float, float] = (0.0, 0.0),
) -> list[Line]:
    """The figures beside the trend: force, valves, gas, timing, bus."""
    builder = source.builder
    has_true = source.has_true_force
    limits = _limits(source.limits)
    judged = {m.name: m for m in checks}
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
    bound = limits[OPENS_CHECK].bound
    fill_min, vent_min = opens_last_minute(builder, snap.t_s)
    for name, is_open, opens, per_min, style in (
            ("fill", snap.fill, snap.fill_opens, fill_min, "green"),
            ("vent", snap.vent, snap.vent_opens, vent_min, "red")):
        row("valves" if name == "fill" else "", f"{name} ",
            ("OPEN  " if is_open else "closed", f"bold {style}" if is_open else "dim"),
            f" {opens:4d} opens  ",
            (f"{per_min}/min", "bold red" if per_min > bound else ""),
            (f" (≤ {bound:g})", "dim"))
    if has_true and math.isfinite(snap.cylinder_fraction):
        initial = builder.initial_cylinder_air_kg if builder is not None else math.nan
        left = initial * snap.cylinder_fraction * 1e3
        row("gas", f"used {snap.air_used_g:.1f} g, left {left:,.0f} g "
            f"({snap.cylinder_fraction:.1%})")
    else:
        row("gas", ("n/a: the cylinder is not on the bus", "dim"))
    p99 = _value(judged, LATENCY_CHECK)
    s99 = _value(judged, BENCH_SELF_CHECK)
    lat_bound = limits[LATENCY_CHECK].bound
    sched_bound = limits[BENCH_SELF_CHECK].bound
    row("timing", f"reply latency p99 {_fmt(p99, '6.2f')} ms", (f" (≤ {lat_bound:g})",
                                                                 "dim"))
    clock = builder.clock if builder is not None else ""
    own = "bench schedule" if clock != "bus" else "LoadCell jitter"
    row("", f"{own} p99 {_fmt(s99, '.0f')} µs",
        (" (simulated)" if clock == "fast" else f" (≤ {sched_bound:g})", "dim"))
    row("", (f"missed replies {snap.missed_replies}",
             "bold red" if snap.missed_replies else ""))
    tx_rate, rx_rate = frame_rates
    rejected = sum(snap.rejected.values())
    bus_errors = snap.rejected.get("bus_errors", 0)
    row("bus", f"frames/s  tx {tx_rate:6,.0f}  rx {rx_rate:6,.0f}")
    row("", (f"rejected {rejected}", "bold red" if rejected else ""),
        f"  error frames {snap.rejected.get('error_frame', 0)}",
        (f"  bus errors {bus_errors}", "bold red") if bus_errors else "")
    controller_rejected = source.controller_rejected
    row("", (f"controller {snap.controller_state}",
             "green" if snap.controller_state == "RUN" else "yellow"),
        (f"  it rejected {sum(controller_rejected.values())}", "dim")
        if controller_rejected else "")
    for i, (kind, end_s) in enumerate(snap.faults):  # hil.faults: what is broken, until when
        row("faults" if i == 0 else "", (kind, "bold magenta"),
            f"  until {end_s:.1f} s ({end_s - snap.t_s:.1f} s left)" if end_s is not None
            else "  to the end")
    return out


def opens_last_minute(builder: RecordBuilder | None, now_s: float) -> tuple[int, int]:
    """Openings of the fill and the vent valve in the minute before ``now_s``, counted as the
    check counts them (a command that opens a closed valve), for the rate "now"; the check
    judges the busiest minute of the whole run."""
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


def checks_box(checks: Sequence[Measurement], width: int, *, has_true_force: bool) -> list[Line]:
    """Every live check in two columns, in a box titled with how many fail."""
    checks = [m for m in checks
              if not (m.name.startswith("estimate.") and has_true_force)]
    # The record's length judges no controller: said in the title while too short, not a cell
    # (the box fits a 120x40 terminal).
    hold = next((m for m in checks if m.name == JUDGED_HOLD_CHECK), None)
    checks = [m for m in checks if m is not hold]
    short = hold is not None and hold.outcome is Outcome.FAIL
    # The checks with a value in two columns; those without one (not judged: not on the bus,
    # not applicable without faults) by name below them, so the box fits a 120x40 terminal.
    unjudged_names = [m.name for m in checks if _not_judged(m)]
    judged = [m for m in checks if not _not_judged(m)]
    half = (len(judged) + 1) // 2
    cell_w = (width - 4 - 2) // 2
    value_w, limit_w = 9, 7
    name_w = max(10, cell_w - value_w - limit_w - 4 - 3)
    lines = []
    for i in range(half):
        line = Line()
        for j, m in enumerate((judged[i], judged[i + half] if i + half < len(judged)
                               else None)):
            cell = Line()
            if m is not None:
                name = m.name if len(m.name) <= name_w else m.name[: name_w - 1] + "…"
                cell.append(f"{name:<{name_w}} ")
                cell.append(f"{compact(m.value, m.unit, value_w):>{value_w}} ")
                cell.append(f"{str(m.limit or ''):<{limit_w}} ", style="dim")  # noqa: RUF010
                cell.append({"pass": "pass", "fail": "FAIL", "info": "info"}[
                    m.outcome.value], style=OUTCOME_STYLE[m.outcome])
            cell.truncate(cell_w, pad=True)
            if j:
                line.append("  ")
            line.append_text(cell)
        lines.append(line)
    if unjudged_names:
        lines += _wrapped("not judged: " + ", ".join(unjudged_names), width - 4, style="dim")
    failed = sum(m.outcome is Outcome.FAIL for m in checks)
    passed = sum(m.outcome is Outcome.PASS for m in checks)
    unjudged = sum(_not_judged(m) for m in checks)
    # "all passing" only when every check was judged: a box of unjudged checks is no pass.
    if failed:
        title, style = f"checks, live on the record so far: {failed} failing", "red"
    elif short and passed:
        title, style = (f"checks, live on the record so far: {passed} passing, too short to "
                        f"judge (longest hold {compact(hold.value, hold.unit)} of "
                        f"{hold.limit.bound:g} s)"), "yellow"
    elif passed and not unjudged:
        title, style = "checks, live on the record so far: all passing", "green"
    elif passed:
        title, style = (f"checks, live on the record so far: {passed} passing, "
                        f"{unjudged} not judged"), "yellow"
    elif checks:
        title, style = "checks: none judged yet", "yellow"
    else:
        title, style = "checks: waiting for samples", "green"
    return box(title, lines or [Line("")], width, style)


def _wrapped(text: str, width: int, *, style: str) -> list[Line]:
    """``text`` in lines of at most ``width`` cells, broken after its commas."""
    out: list[str] = []
    for word in text.split(" "):
        if out and len(out[-1]) + 1 + len(word) <= width:
            out[-1] += " " + word
        else:
            out.append(word)
    return [Line(chunk, style=style) for chunk in out]


def _not_judged(m: Measurement) -> bool:
    """A check the view shows as "not judged": no value, no limit, a reason."""
    return math.isnan(m.value) and m.outcome is Outcome.INFO and bool(m.detail)


def _limits(overrides: Mapping[str, float]) -> dict[str, Limit]:
    """The checks' limits, for the bounds shown. A name that is no check is left out here: the
    live checks say so in their box, and the run's own evaluation refuses it."""
    try:
        return resolve_limits({k: v for k, v in overrides.items() if k in DEFAULT_LIMITS})
    except ConfigError:  # a bound that is no number: the checks box says which
        return resolve_limits()


def _value(judged: Mapping[str, Measurement], name: str) -> float:
    m = judged.get(name)
    return m.value if m is not None else math.nan


def _fmt(value: float | None, spec: str = ".2f") -> str:
    if value is None or not math.isfinite(value):
        return "n/a"
    return f"{value:{spec}}"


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
    # The band's edges as lines too: a background colour alone is lost on a monochrome
    # terminal (and in a copied screen).
    ok_b = present & np.isfinite(band_lo) & np.isfinite(band_hi)
    for edge in (band_hi, band_lo):
        for x, r in zip(np.flatnonzero(ok_b), row_of(edge[ok_b]), strict=True):
            chars[r][x] = "╌"
            styles[r][x] = "grey50 " + _BAND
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
        line.append_text(styled_line(chars[r], styles[r]))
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
        line.append_text(styled_line(cells, cell_styles))
        lines.append(line)
    legend = Line("        ")
    if has_true_force:
        legend.append("● true ", style="bold green")
    else:
        legend.append("no true force ", style="yellow")
    legend.append("• estimate ", style="bold bright_cyan")
    legend.append("│ measured ", style="grey50")
    legend.append("╌╌", style="grey50 " + _BAND)
    legend.append(" band ", style="dim")
    legend.append("█", style="green")
    legend.append(" fill ", style="dim")
    legend.append("█", style="red")
    legend.append(" vent open", style="dim")
    lines.append(legend)
    return lines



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
