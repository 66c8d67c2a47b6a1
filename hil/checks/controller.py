"""The controller's health: how it failed, if it did (``controller.failures``), and watchdog
closes nothing called for (``controller.unprompted_watchdog_closes``)."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from hil.checks.measurement import Limit, Measurement
from hil.checks.record import RunRecord
from hil.checks.specs import SPECS
from hil.protocol.timing import WATCHDOG_S

_FAILURES = SPECS["controller.failures"]
_UNPROMPTED = SPECS["controller.unprompted_watchdog_closes"]
_GAP = "timing.loadcell_gap_max_s"


def measure(record: RunRecord, lim: Mapping[str, Limit]) -> list[Measurement]:
    """``controller.failures`` of ``record``: when and how the controller died, hung or was cut
    off."""
    failures = record.controller_failures
    return [_FAILURES.judge(len(failures), lim, at_s=failures[0][0] if failures else None,
                            detail="; ".join(how for _, how in failures)),
            unprompted_closes(record, lim)]


def _prompted(record: RunRecord, gap_limit_s: float) -> list[tuple[float, float]]:
    """The stretches of run time in which a watchdog close has a cause: a fault window (and a
    watchdog after it), a stretch without a valid LoadCell (:func:`hil.checks.failsafe.gaps`),
    a gap in the bench's own LoadCells over ``gap_limit_s`` (a host stall: the bench's, judged
    by ``timing.loadcell_gap_max_s``); each widened by two periods for the close's way back."""
    from hil.checks.failsafe import gaps

    slack = 2 * record.sample_period_s
    end = record.duration_s
    spans = [(w.start_s - slack, (end if w.end_s is None else w.end_s) + WATCHDOG_S + slack)
             for w in record.faults]
    spans += [(a - slack, b + slack) for a, b in gaps(record)]
    spans += [(t - gap - slack, t + gap + slack) for t, gap in record.loadcell_gaps
              if gap > gap_limit_s]
    return spans


def unprompted_closes(record: RunRecord, lim: Mapping[str, Limit]) -> Measurement:
    """``controller.unprompted_watchdog_closes``: watchdog closes with nothing to close for.

    A controller's watchdog closes the valves when its LoadCells stop; a close while they came
    on time changed the run (the plant lost its command) and, unjudged, would read as a pass.
    One the bench's own stall explains is the bench's (``timing.loadcell_gap_max_s`` fails and
    the run is inconclusive); one no stall, fault or silence explains is the controller's."""
    closes = record.watchdog_close_t_s
    if closes is None:
        return Measurement.unjudged(_UNPROMPTED.name, _UNPROMPTED.unit, lim[_UNPROMPTED.name],
                                    "not known: the record does not keep watchdog closes")
    spans = _prompted(record, lim[_GAP].bound)
    alone = [float(t) for t in np.asarray(closes, dtype=float)
             if not any(a <= t <= b for a, b in spans)]
    return _UNPROMPTED.judge(
        len(alone), lim, at_s=alone[0] if alone else None,
        detail=(f"{closes.size} watchdog close(s) in the run; "
                + (f"{len(alone)} with LoadCells arriving on time, no fault and no bench "
                   "stall before it: the controller's watchdog closed for nothing, at "
                   + ", ".join(f"{t:.2f} s" for t in alone[:5])
                   if alone else "every one after a fault, a silence or a stall")
                if closes.size else "no watchdog close"))
