"""The valve checks: interlock, opening rate, shortest opening, duty cycle (``valves.*``), from
the commands applied to the plant."""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from hil.checks.measurement import Limit, Measurement
from hil.checks.record import RunRecord
from hil.checks.specs import SPECS

_INTERLOCK = SPECS["valves.interlock_violations"]
_OPENS = SPECS["valves.max_opens_per_min"]
_ON_TIME = SPECS["valves.min_on_time_s"]
_DUTY = SPECS["valves.duty_cycle"]


def _valve_intervals(record: RunRecord, which: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Open intervals ``(starts, ends)`` of one valve from the applied command events."""
    times = record.valve_t_s
    state = which.astype(bool)
    prev = np.concatenate(([False], state[:-1]))
    starts = times[state & ~prev]
    ends = times[~state & prev]
    if ends.size < starts.size:
        ends = np.append(ends, record.duration_s)
    return starts, ends


def measure(record: RunRecord, lim: Mapping[str, Limit]) -> list[Measurement]:
    """The ``valves.*`` checks of ``record`` judged by the resolved limits ``lim``."""
    both = record.valve_fill & record.valve_vent
    out = [_INTERLOCK.judge(
        int(both.sum()), lim,
        at_s=float(record.valve_t_s[int(np.argmax(both))]) if both.any() else None,
        detail="commands opening fill and vent together")]
    worst_rate, rate_at, rate_valve = 0.0, None, ""
    shortest, short_at, short_valve = math.inf, None, ""
    duty = {}
    for name, which in (("fill", record.valve_fill), ("vent", record.valve_vent)):
        starts, ends = _valve_intervals(record, which)
        duty[name] = float(np.sum(ends - starts)) / max(record.duration_s, 1e-9)
        if starts.size:
            # Openings in any 60 s window: for each opening, those in the minute it begins.
            counts = np.searchsorted(starts, starts + 60.0, side="left") - np.arange(starts.size)
            i = int(np.argmax(counts))
            if counts[i] > worst_rate:
                worst_rate, rate_at, rate_valve = float(counts[i]), float(starts[i]), name
            durations = ends - starts
            j = int(np.argmin(durations))
            if durations[j] < shortest:
                shortest, short_at, short_valve = float(durations[j]), float(starts[j]), name
    opens_detail = f"{rate_valve} valve openings in the busiest 60 s window" if rate_valve else ""
    unsolicited = int(record.valve_unsolicited.sum())
    if unsolicited:
        # The plant obeyed commands that answered no LoadCell: say so where the wear shows.
        opens_detail += (f" ({unsolicited} of the run's valve changes were made by ValveCmd "
                         "frames that answered no LoadCell: see bus.unsolicited_commands)")
    out.append(_OPENS.judge(
        worst_rate, lim, at_s=rate_at,
        detail=opens_detail,
        fill_opens=int(_valve_intervals(record, record.valve_fill)[0].size),
        vent_opens=int(_valve_intervals(record, record.valve_vent)[0].size)))
    out.append(_ON_TIME.judge(
        shortest if math.isfinite(shortest) else math.inf, lim, at_s=short_at,
        detail=f"shortest {short_valve} valve opening" if short_valve else "no valve opened"))
    busiest = max(duty, key=duty.get)
    out.append(_DUTY.judge(
        duty[busiest], lim, detail=f"{busiest} valve open for this fraction of the run", **duty))
    return out
