"""The dashboard at 80x24 (issue 10: check names were cut and the checks box fell off the
screen) and without colour (the band was only a background)."""

from __future__ import annotations

import io

from rich.console import Console

from hil.dashboard import Dashboard, trend_lines
from hil.runner.run import RunOptions, run_bench
from tests.dashboard.test_dashboard_view import _row


def _watched(width: int, height: int):
    console = Console(file=io.StringIO(), force_terminal=True, width=width, height=height)
    view = Dashboard(console, keys=False, checks_period_s=0.0)
    result = run_bench(RunOptions(controller="ma", deadband_lbf=1.25, duration_s=80, seed=1),
                       on_loop=view.attach)
    view.close()
    return result, view.render().plain.splitlines()


def test_at_80x24_it_says_so_and_keeps_every_failing_check_whole():
    result, lines = _watched(80, 24)
    assert len(lines) <= 24 and all(len(line) <= 80 for line in lines)
    text = "\n".join(lines)
    assert "too small (80x24" in text
    failing = [m.name for m in result.failures()]
    assert len(failing) >= 3
    for name in failing:  # whole names, each with FAIL: none cut, none fallen off
        assert any(line.startswith(f"  FAIL {name} ") for line in lines), name
    assert f"checks {len(failing)} failing" in text
    assert "setpoint" in text and "opens" in text  # the figures, as far as they fit


def test_a_large_terminal_keeps_the_full_view():
    _result, lines = _watched(120, 40)
    text = "\n".join(lines)
    assert "too small" not in text and "checks, live on the record so far" in text


def test_the_band_has_edges_without_colour():
    rows = [_row(k * 0.1, 30.0, 30.0) for k in range(600)]
    lines = trend_lines(rows, width=68, height=12)
    plot = [line.plain[8:] for line in lines[:12]]
    edges = [r for r, text in enumerate(plot) if text.count("╌") > 50]  # in plain text
    setpoint = next(r for r, text in enumerate(plot) if "◉" in text)  # true = estimate here
    assert len(edges) == 2 and edges[0] < setpoint < edges[1], "\n".join(plot)
    assert "╌╌ band" in lines[-1].plain  # the legend shows the edge too
