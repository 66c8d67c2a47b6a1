"""The controller contract's wall-clock times: one home for the stub, the bench and the docs.

``fixtures/vbs.dbc`` states them in its comments (cantools gives no attribute for them) and
``docs/protocol.md`` in "The controller's contract"; a test reads both and checks they agree with
these numbers.
"""

from __future__ import annotations

#: A controller that has accepted a LoadCell closes both valves and sends one ValveCmd with Mode
#: WATCHDOG after this much wall clock without a valid one.
WATCHDOG_S = 0.5

#: ControllerStatus interval of wall clock while no LoadCell arrives (and, in sample time, the
#: period of the every-10th-LoadCell heartbeat at the DBC's 10 Hz cycle).
HEARTBEAT_S = 1.0
