"""The controller's health: how it failed, if it did (``controller.failures``), and watchdog
closes nothing called for (``controller.unprompted_watchdog_closes``)."""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from hil.checks.measurement import Limit, Measurement
from hil.checks.record import RunRecord
from hil.checks.specs import SPECS
from hil.protocol.timing import WATCHDOG_S

_FAILURES = SPECS["controller.failures"]
_UNPROMPTED = SPECS["controller.unprompted_watchdog_closes"]


#: How a loop before the check judged it recorded an event-contract run in which nothing came
#: from a controller (a report of then holds it in its list: counted once).
NO_CONTROLLER = ("no ValveCmd and no status from the controller in the whole run (the event "
                 "contract owes no reply): nothing shows a controller on the bus")


def no_controller_text(duration_s: float) -> str:
    """How ``controller.failures`` names it (:func:`no_controller`), with how long the run was:
    a run cut short was not "the whole run" its scenario asked for."""
    return (f"no ValveCmd and no status from the controller in the run's {duration_s:g} s (the "
            "event contract owes no reply): nothing shows a controller on the bus")


def no_controller(record: RunRecord) -> bool:
    """Under the ``event`` reply contract no reply is owed, so a run with no ValveCmd and no
    ControllerStatus at all cannot tell a controller that holds its valves from no controller
    on the bus: a failure, or a hold the vehicle keeps by itself would pass with nobody there.
    (Under ``echo`` and ``any`` the missed replies say it.)"""
    return (record.reply_contract == "event" and not record.valve_t_s.size
            and not record.heartbeat_t_s.size)


def measure(record: RunRecord, lim: Mapping[str, Limit]) -> list[Measurement]:
    """``controller.failures`` of ``record``: when and how the controller died, hung or was cut
    off, or that nothing showed one on the bus (:func:`no_controller`)."""
    failures = list(record.controller_failures)
    # A report written when the loop itself recorded it holds it already: counted once.
    if no_controller(record) and not any(how == NO_CONTROLLER for _, how in failures):
        failures.append((record.duration_s, no_controller_text(record.duration_s)))
    return [_FAILURES.judge(len(failures), lim, at_s=failures[0][0] if failures else None,
                            detail="; ".join(how for _, how in failures)),
            unprompted_closes(record, lim)]


#: The fault kinds that can keep a controller from LoadCells it accepts (lost, corrupted, out of
#: sequence or out of range, or the controller itself stopped): only their windows explain a
#: watchdog close. A sensor's offset or a leaking valve does not; a delay only if it is long
#: enough to be a silence to a watchdog (:func:`_starving`).
_STARVING_KINDS = frozenset({
    "bus.silence", "bus.drop", "bus.bad_crc", "bus.bad_dlc", "bus.counter_freeze",
    "bus.counter_skip", "bus.reorder", "bus.babble", "bus.error_frames", "sensor.out_of_range"})


def _starving(window) -> bool:
    if window.kind == "bus.delay":
        return window.params.get("delay_ms", 0.0) / 1e3 >= WATCHDOG_S / 2
    return window.kind in _STARVING_KINDS or window.kind.startswith("controller.")


def _gap_spans(record: RunRecord) -> list[tuple[float, float]]:
    """Around every gap of half the watchdog or more in the bench's own LoadCells (widened by
    two periods for a close's way back); past the last noted one if the list is full, since
    the gaps after it went unnoted."""
    from hil.checks.builder import GAP_NOTES_MAX

    slack = 2 * record.sample_period_s
    spans = [(t - gap - slack, t + gap + slack) for t, gap in record.loadcell_gaps]
    if len(record.loadcell_gaps) >= GAP_NOTES_MAX:
        spans.append((record.loadcell_gaps[-1][0], math.inf))
    return spans


def _prompted(record: RunRecord) -> list[tuple[float, float]]:
    """The stretches of run time in which a watchdog close has a cause: before the first
    LoadCell's answer, a window of a fault that can starve the controller of LoadCells (and a
    watchdog after it), a stretch without a valid LoadCell (:func:`hil.checks.failsafe.gaps`),
    a gap in the bench's own LoadCells (:func:`_gap_spans`: a stall, the bench's,
    ``timing.loadcell_gap_max_s`` says inconclusive); each widened by two periods for the
    close's way back."""
    from hil.checks.failsafe import gaps

    slack = 2 * record.sample_period_s
    end = record.duration_s
    first = float(record.t_s[0]) if record.samples else end
    spans = [(-math.inf, first + slack)]
    spans += [(w.start_s - slack, (end if w.end_s is None else w.end_s) + WATCHDOG_S + slack)
              for w in record.faults if _starving(w)]
    spans += [(a - slack, b + slack) for a, b in gaps(record)]
    return spans + _gap_spans(record)


def closes_at_gaps(record: RunRecord) -> list[float]:
    """The watchdog closes that came at a gap of half the watchdog or more in the bench's own
    LoadCells: whatever the gap's length, the stall may have tripped them."""
    closes = record.watchdog_close_t_s
    if closes is None:
        return []
    spans = _gap_spans(record)
    return [float(c) for c in closes if any(a <= c <= b for a, b in spans)]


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
    spans = _prompted(record)
    alone = [float(t) for t in np.asarray(closes, dtype=float)
             if not any(a <= t <= b for a, b in spans)]
    if math.isnan(record.loadcell_gap_max_s) and alone:
        # A bystander's record or a bus log: a close that no silence on the bus, no fault
        # explains may be a stall of the sender's host (a fast run's log keeps simulated time),
        # which only the bench's own send times could tell from the controller's doing. Not the
        # controller's failure, and no pass either: unknown.
        return Measurement.unknown_answer(
            _UNPROMPTED.name, _UNPROMPTED.unit, lim[_UNPROMPTED.name],
            f"unknown: {len(alone)} watchdog close(s) that no silence on the bus or fault "
            "explains, and no send times of the bench's own to tell a stall of its host from "
            "the controller's doing (a bystander's record or a bus log)", at_s=alone[0])
    return _UNPROMPTED.judge(
        len(alone), lim, at_s=alone[0] if alone else None,
        detail=(f"{closes.size} watchdog close(s) in the run; "
                + (f"{len(alone)} with LoadCells arriving on time, no fault and no bench "
                   "stall before it: the controller's watchdog closed for nothing, at "
                   + ", ".join(f"{t:.2f} s" for t in alone[:5])
                   if alone else "every one after a fault, a silence or a stall")
                if closes.size else "no watchdog close"))
