"""Plots and static HTML reports of runs and sweeps (matplotlib, the optional ``plot`` extra).

- :func:`write_run_report` makes ``DIR/report.html`` from a run folder: the checks table, the
  paper's Fig. 9-12 view (error against setpoint with the deadband, valve states beneath) and the
  force traces, every image embedded, nothing fetched from the network.
- :func:`write_sweep_report` does the same for ``hil sweep``'s table.
- :func:`report_after_run` is what ``hil run`` calls: it writes the report when matplotlib is
  installed and says so when it is not, without ever failing the run.

Nothing here imports matplotlib until a plot is drawn, so the bench runs without it.
"""

from __future__ import annotations

from hil.report.html import (
    REPORT_HTML,
    judge_and_write_run_report,
    report_after_run,
    write_run_report,
    write_sweep_report,
)
from hil.report.plots import PlotUnavailableError, have_matplotlib

__all__ = [
    "REPORT_HTML",
    "PlotUnavailableError",
    "have_matplotlib",
    "judge_and_write_run_report",
    "report_after_run",
    "write_run_report",
    "write_sweep_report",
]
