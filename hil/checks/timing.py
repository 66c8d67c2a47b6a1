"""The timing checks: reply latency, missed and mismatched replies, heartbeats and the bench's
own schedule (``timing.*``)."""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from hil.checks.builder import GAP_NOTE_S
from hil.checks.controller import closes_at_gaps
from hil.checks.measurement import Limit, Measurement, Outcome
from hil.checks.record import RunRecord
from hil.checks.specs import SPECS
from hil.protocol.timing import WATCHDOG_S

_LATENCY = SPECS["timing.response_latency_p99_ms"]
_MISSED = SPECS["timing.missed_replies"]
_MISMATCHES = SPECS["timing.counter_mismatches"]
_HEARTBEAT = SPECS["timing.heartbeat_period_max_s"]
_SCHEDULE = SPECS["timing.bench_schedule_error_p99_us"]
_BENCH_LATE = SPECS["timing.missed_while_bench_late"]
_GAP = SPECS["timing.loadcell_gap_max_s"]

#: A frame sent later than this fraction of the sample period (a host or bench stall) cut short
#: the reply window it opens and the one it closes: a reply missed in such a window is the
#: bench's, not the controller's (at 1 kHz: 100 µs; at 10 Hz: 10 ms).
BENCH_LATE_FRACTION = 0.1


def bench_late(error_s: float, next_error_s: float, period_s: float) -> bool:
    """Whether the bench was late for one frame's reply window: the frame left
    ``error_s`` late, the next one ``next_error_s`` (NaN or 0: on time)."""
    limit = BENCH_LATE_FRACTION * period_s
    return abs(error_s) > limit or abs(next_error_s) > limit


def bench_late_windows(record: RunRecord) -> np.ndarray:
    """Per sample: the bench was late for its reply window (:func:`bench_late` on every sample
    and the one after it; the last has none after it). The same rule as the pairing's, from the
    trace alone, so a recorded run is judged as it was live."""
    late = np.abs(record.schedule_error_s) > BENCH_LATE_FRACTION * record.sample_period_s
    out = late.copy()
    out[:-1] |= late[1:]
    return out


def first_time(record: RunRecord, mask: np.ndarray) -> float | None:
    """The time of the first sample where ``mask`` holds, None if it never does."""
    return float(record.t_s[int(np.argmax(mask))]) if mask.any() else None


def _foreign_note(record: RunRecord) -> str:
    """Missed replies among another sender's LoadCell frames are not the controller's alone."""
    foreign = (record.foreign_frames or {}).get("LoadCell", 0)
    if not foreign:
        return ""
    return (f", among {foreign} LoadCell frames from another sender on the bench's ID (see "
            "bus.foreign_frames): a controller rejects counters out of sequence")


def measure(record: RunRecord, lim: Mapping[str, Limit]) -> list[Measurement]:
    """The ``timing.*`` checks of ``record`` judged by the resolved limits ``lim``."""
    latency = record.latency_s[~np.isnan(record.latency_s)]
    p99 = float(np.percentile(latency, 99)) * 1e3 if latency.size else math.nan
    worst = int(np.nanargmax(record.latency_s)) if latency.size else None
    # A LoadCell a bus fault kept off the wire, or sent corrupted, is owed no reply; one missed
    # in a window the bench was late for (a host stall) is the bench's.
    unanswered = np.isnan(record.latency_s) & record.loadcell_sent_ok
    off_wire = int(record.samples - record.loadcell_sent_ok.sum())
    bench_was_late = bench_late_windows(record)
    missed = unanswered & ~bench_was_late
    theirs = unanswered & bench_was_late
    late_frames = int(np.count_nonzero(
        np.abs(record.schedule_error_s) > BENCH_LATE_FRACTION * record.sample_period_s))
    worst_late_ms = float(np.nanmax(np.abs(record.schedule_error_s))) * 1e3 if record.samples \
        else 0.0
    out = [
        _LATENCY.judge(p99, lim, at_s=None if worst is None else float(record.t_s[worst]),
                       detail="LoadCell sent → its ValveCmd received"),
        _MISSED.judge(int(missed.sum()), lim, at_s=first_time(record, missed),
                      detail="LoadCell frames that got no ValveCmd echoing their counter"
                      + (f" (and {int(theirs.sum())} more in windows the bench was late for, "
                         "timing.missed_while_bench_late)" if theirs.any() else "")
                      + _foreign_note(record)
                      + (f" ({off_wire} that a bus fault kept off the wire or corrupted are "
                         "owed none)" if off_wire else "")),
        _MISMATCHES.judge(record.counter_mismatches, lim,
                          detail="ValveCmd frames echoing a counter the bench was not waiting "
                          "for"),
    ]
    beats = np.concatenate(([0.0], record.heartbeat_t_s, [record.duration_s]))
    gaps = np.diff(beats)
    gap_at = float(beats[int(np.argmax(gaps))]) if gaps.size else None
    out.append(_HEARTBEAT.judge(
        float(gaps.max()) if gaps.size else math.nan, lim, at_s=gap_at,
        detail="longest time without a ControllerStatus (from the start, to the end)"))
    schedule = record.schedule_error_s[~np.isnan(record.schedule_error_s)]
    sched_p99 = float(np.percentile(np.abs(schedule), 99)) * 1e6 if schedule.size else 0.0
    out.append(_SCHEDULE.judge(
        sched_p99, lim,
        detail="simulated clock: the bench cannot be late" if record.clock == "fast"
        else "the bench's own LoadCell send time against its deadline"))
    out.append(_BENCH_LATE.judge(
        int(theirs.sum()), lim, at_s=first_time(record, theirs),
        detail=f"LoadCell frames unanswered in a reply window the bench cut short: it sent the "
        f"frame or the next one more than {BENCH_LATE_FRACTION:g} of a period late "
        f"({late_frames} frames late, the worst {worst_late_ms:.3g} ms): the bench's, not the "
        "controller's; the run cannot judge them"))
    out.append(loadcell_gap(record, lim))
    return out


def loadcell_gap(record: RunRecord, lim: Mapping[str, Limit]) -> Measurement:
    """``timing.loadcell_gap_max_s``: the longest wall-clock gap between two LoadCells the bench
    sent one after the other. In a fast run the sample clock is simulated but a controller's
    watchdog runs on the wall clock, so a host stall between two sends is a silence it may close
    the valves for, which the schedule check (0 on that clock) cannot see; in real time a
    single stall hides in a p99. Not measured (a bystander's record, a bus log): not judged."""
    gap = record.loadcell_gap_max_s
    if math.isnan(gap):
        return Measurement.unjudged(
            _GAP.name, _GAP.unit, lim[_GAP.name],
            "not measured: the record has no wall-clock send times of the bench's own (a "
            "bystander's record or a bus log)")
    long = len(record.loadcell_gaps)
    tripped = closes_at_gaps(record)
    if tripped and _GAP.judge(gap, lim).outcome is not Outcome.FAIL:
        # Under the limit, but the controller's watchdog closed at the gap: with its own
        # scheduling on top, the stall may have tripped it; the run is not the one asked for.
        return Measurement(_GAP.name, gap, _GAP.unit, lim[_GAP.name], Outcome.FAIL,
                           tripped[0], f"a watchdog close at {tripped[0]:.2f} s came at a gap "
                           f"of {GAP_NOTE_S:g} s or more in the bench's LoadCells: a stall of "
                           "the host may have tripped it, so the run is not the one asked for")
    return _GAP.judge(
        gap, lim, at_s=record.loadcell_gap_at_s,
        detail="wall clock between two LoadCells sent one after the other (a fault's silence "
        "excepted): a stall of the host or the bench that a controller's watchdog "
        f"({WATCHDOG_S:g} s) may have taken for a lost sensor"
        + (f"; {long} gap(s) of {GAP_NOTE_S:g} s or more" if long else ""))
