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

import importlib
from typing import Any

#: Each name of the package, by the module that defines it: imported when first asked for, so
#: that ``hil run`` starting the page's drawing does not import the report's modules itself.
_WHERE = {
    "REPORT_HTML": "hil.report.html",
    "judge_and_write_run_report": "hil.report.html",
    "write_run_report": "hil.report.html",
    "write_sweep_report": "hil.report.html",
    "report_after_run": "hil.report.after_run",
    "PlotUnavailableError": "hil.report.plots",
    "have_matplotlib": "hil.report.plots",
}

__all__ = sorted(_WHERE)


def __getattr__(name: str) -> Any:
    if name not in _WHERE:
        raise AttributeError(f"module 'hil.report' has no attribute {name!r}")
    value = getattr(importlib.import_module(_WHERE[name]), name)
    globals()[name] = value  # once: later lookups (and a test's monkeypatch) see it plainly
    return value
