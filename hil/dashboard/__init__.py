"""The live terminal dashboard of a run (``hil run``) or of a bus (``hil watch``).

One module per concern:

- :mod:`~hil.dashboard.source`: :class:`DashboardSource`, what the dashboard reads from a
  :class:`hil.runner.loop.ClosedLoop` or a :class:`hil.observer.BusObserver` (no true force);
- :mod:`~hil.dashboard.render`: the view, pure: snapshot, recent rows and live checks → lines;
- :mod:`~hil.dashboard.text`: those lines of styled runs, and the frame rich draws of them;
- :mod:`~hil.dashboard.live`: the live checks, judged on the builder's record so far;
- :mod:`~hil.dashboard.terminal`: :class:`Dashboard`, rich ``Live``, the ``q`` key, termios;
- :mod:`~hil.dashboard.sched`: :func:`step_aside`, out of a real-time loop's way.

Keys (when standard input is a terminal): ``q`` quits: it stops ``hil run`` as Ctrl-C does (the
files keep everything recorded) and ends ``hil watch``.
"""

from hil.dashboard.render import OUTCOME_STYLE, SIDE_WIDTH, WINDOW_S, compact, trend_lines
from hil.dashboard.sched import step_aside
from hil.dashboard.source import DashboardSource, Snapshot, missing_members
from hil.dashboard.terminal import Dashboard, interrupt_main
from hil.dashboard.text import Frame, Line

__all__ = [
    "OUTCOME_STYLE",
    "SIDE_WIDTH",
    "WINDOW_S",
    "Dashboard",
    "DashboardSource",
    "Frame",
    "Line",
    "Snapshot",
    "compact",
    "interrupt_main",
    "missing_members",
    "step_aside",
    "trend_lines",
]
