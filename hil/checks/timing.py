"""The timing checks: reply latency, missed and mismatched replies, heartbeats and the bench's
own schedule (``timing.*``)."""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from hil.checks.measurement import Limit, Measurement
from hil.checks.record import RunRecord
from hil.checks.specs import SPECS

_LATENCY = SPECS["timing.response_latency_p99_ms"]
_MISSED = SPECS["timing.missed_replies"]
_MISMATCHES = SPECS["timing.counter_mismatches"]
_HEARTBEAT = SPECS["timing.heartbeat_period_max_s"]
_SCHEDULE = SPECS["timing.bench_schedule_error_p99_us"]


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
    # A LoadCell a bus fault kept off the wire, or sent corrupted, is owed no reply.
    missed = np.isnan(record.latency_s) & record.loadcell_sent_ok
    off_wire = int(record.samples - record.loadcell_sent_ok.sum())
    out = [
        _LATENCY.judge(p99, lim, at_s=None if worst is None else float(record.t_s[worst]),
                       detail="LoadCell sent → its ValveCmd received"),
        _MISSED.judge(int(missed.sum()), lim, at_s=first_time(record, missed),
                      detail="LoadCell frames that got no ValveCmd echoing their counter"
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
    return out
