"""The plots show the faults: shaded windows, failed checks marked, a zoomed error panel and
valve openings too short for a pixel drawn wide enough to see (issue 9)."""

from __future__ import annotations

import numpy as np
import pytest

from hil.faults import FaultSchedule, parse_fault
from hil.report.plots import MIN_OPENING_FRACTION, SIZE, _openings, have_matplotlib, png_size
from hil.runner.run import RunOptions, run_bench

pytestmark = pytest.mark.skipif(not have_matplotlib(), reason="needs matplotlib")


def test_a_short_opening_is_drawn_at_least_the_minimum_width():
    t = np.arange(0.0, 300.0, 0.1)
    state = np.zeros(t.size, dtype=bool)
    state[1000] = True  # one 0.1 s opening in a 300 s run
    ((start, width),) = _openings(t, state, 300.0)
    assert start == pytest.approx(100.0) and width == pytest.approx(300.0 * MIN_OPENING_FRACTION)
    state[2000:2100] = True
    assert _openings(t, state, 300.0)[1][1] == pytest.approx(10.0)


def test_the_plots_of_a_faulted_run_are_drawn_with_its_failures():
    from hil.report.plots import error_plot, force_plot

    result = run_bench(RunOptions(duration_s=60, deadband_lbf=2.5, faults=FaultSchedule((
        parse_fault("valve.fill_stuck_open@20+10"), parse_fault("sensor.noise@40")))))
    assert result.failures()
    for plot in (error_plot, force_plot):
        image = plot(result.loop.record, measurements=result.measurements)
        assert png_size(image) == SIZE
