"""The dashboard's view on real runs and real bus logs, rendered by rich into a recorded console."""

from __future__ import annotations

import io
import math

import pytest
from rich.console import Console

from hil.dashboard import Dashboard, compact, trend_lines
from hil.observer import observe_log
from hil.runner.run import RunOptions, run_bench
from hil.trace import TraceRow

NAN = math.nan


def _console() -> Console:
    return Console(file=io.StringIO(), force_terminal=True, width=120, height=40)


def test_the_dashboard_shows_what_the_run_judges_and_leaves_the_run_alone(tmp_path):
    options = RunOptions(controller="ma", deadband_lbf=1.25, duration_s=80, seed=1,
                         out_dir=tmp_path / "run")
    view = Dashboard(_console(), keys=False, checks_period_s=0.0)
    watched = run_bench(options, on_loop=view.attach)
    view.close()
    view.close()  # idempotent
    alone = run_bench(RunOptions(controller="ma", deadband_lbf=1.25, duration_s=80, seed=1))
    # Lock-step is bit-reproducible: a dashboard drawing beside it changes nothing (but the
    # wall-clock reply latency, which no two runs share).
    def figures(result):
        return [(m.name, m.value, m.outcome) for m in result.measurements
                if m.name not in ("timing.response_latency_p99_ms", "timing.loadcell_gap_max_s")]

    assert figures(watched) == figures(alone)
    assert view.frames >= 2
    frame = view.render().plain
    lines = frame.splitlines()
    assert all(len(line) <= 120 for line in lines) and len(lines) <= 40
    # The live checks are the run's checks (gas aside: the plant's last step is after the
    # last sample), with the run's outcomes.
    shown = {m.name: m for m in view._checks}
    for m in watched.measurements:
        if m.name.startswith("gas."):
            continue
        assert shown[m.name].outcome is m.outcome, m.name
        assert shown[m.name].value == pytest.approx(m.value, nan_ok=True), m.name
    assert "checks, live on the record so far: " in frame and " failing" in frame
    for failing in ("stability.limit_cycle_segments", "valves.max_opens_per_min"):
        line = next(line for line in lines if failing in line)
        assert "FAIL" in line.split(failing, 1)[1][:40], line
    # The valves: opens as the check counts them, and the last minute against the limit.
    extra = watched.check("valves.max_opens_per_min").extra
    assert f"fill {'OPEN  ' if watched.loop.record.fill[-1] else 'closed'} " \
           f"{extra['fill_opens']:4d} opens" in frame
    assert f"{extra['vent_opens']:4d} opens" in frame
    per_minute = [int(part.split("/min")[0].split()[-1]) for part in frame.split("opens")[1:3]]
    assert max(per_minute) > 10  # this controller chatters: the view says so
    assert "t    79.9 / 80.0 s 100%" in frame


def test_the_view_of_a_bus_log_says_what_the_bus_cannot_tell(tmp_path):
    run_bench(RunOptions(controller="kf", deadband_lbf=2.5, duration_s=40,
                         out_dir=tmp_path / "run"))
    observer = observe_log(tmp_path / "run" / "bus.blf")
    view = Dashboard(_console(), keys=False)
    view._source = observer
    frame = view.render().plain
    assert "watching " in frame and "bus.blf" in frame
    assert "no true force on the bus" in frame
    assert "true         n/a (not on the bus)" in frame
    assert "gas    n/a: the cylinder is not on the bus" in frame
    assert "LoadCell jitter p99 0 µs" in frame  # the bench's frames, on their nominal times
    for line in frame.splitlines():
        if "stability.max_overshoot_lbf" in line:
            assert "not judged" in line
    assert "estimate.rms_error_lbf" in frame
    assert "controller RUN" in frame


def _row(t, setpoint, true, fill=False, vent=False, *, measured=None, estimate=None):
    return TraceRow(
        t_s=t, setpoint_lbf=setpoint, deadband_lbf=2.5, force_true_lbf=true,
        force_measured_lbf=true + 0.5 if measured is None else measured,
        estimate_lbf=true - 0.2 if estimate is None else estimate, fill=fill, vent=vent,
        off_bottom=False, wet_weight_lbf=60.0, cylinder_air_kg=2.7,
        air_per_buoyancy_kg_per_lbf=0.86, latency_s=0.002, schedule_error_s=0.0)


def test_trend_puts_the_force_where_it_is_and_the_valves_beneath():
    # 60 s: force at 45 for 30 s with the fill valve open, then 15 with both closed.
    rows = [_row(k * 0.1, 45.0 if k < 300 else 15.0, 45.0 if k < 300 else 15.0,
                 fill=k < 300) for k in range(600)]
    lines = trend_lines(rows, width=68, height=12)
    assert len(lines) == 12 + 5
    assert all(line.cell_len <= 68 for line in lines)
    plot = [line.plain[8:] for line in lines[:12]]

    def row_of(col: int) -> int:
        return next(r for r, text in enumerate(plot) if text[col] in "●◉")

    assert row_of(2) < row_of(57)  # 45 lbf is drawn above 15 lbf
    assert lines[0].plain.startswith(" ") and "┤" in lines[0].plain
    fill = lines[14].plain
    vent = lines[15].plain
    assert fill.startswith("  fill │") and vent.startswith("  vent │")
    assert set(fill[8:8 + 28]) == {"█"} and set(fill[8 + 32:]) == {"─"}
    assert set(vent[8:]) == {"─"}
    # The band is drawn where the setpoint is: its background covers the true force's cell.
    band_cells = [style for text, style in lines[row_of(2)].parts if "●" in text or "◉" in text]
    assert band_cells and all("on grey23" in style for style in band_cells)


def test_trend_without_true_force_and_before_the_first_sample():
    rows = [_row(k * 0.1, 30.0, NAN, measured=31.0, estimate=30.5)._replace(
        wet_weight_lbf=NAN, cylinder_air_kg=NAN, air_per_buoyancy_kg_per_lbf=NAN, latency_s=0.01)
        for k in range(100)]
    lines = trend_lines(rows, width=60, height=8, has_true_force=False)
    text = "\n".join(line.plain for line in lines)
    assert "●" not in text and "•" in text and "no true force" in text
    assert "waiting for the first sample" in trend_lines([], 60, 8)[0].plain


def test_compact_values_fit_their_column():
    assert compact(0.004662, "lbf") == "0.005 lbf"
    assert compact(172614.0, "us") == "172614 us"
    assert compact(3.0, "count") == "3"
    assert compact(NAN, "s") == "n/a"
