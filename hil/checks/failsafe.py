"""The fail-safe proof: ``safety.watchdog_close_s``.

For every stretch of the run in which no valid LoadCell went out for longer than the watchdog
(:data:`hil.protocol.WATCHDOG_S`; a ``bus.silence``, a run of drops, bad CRCs or counters a
controller must reject: the record's ``loadcell_sent_ok``), the time from the last valid LoadCell
to both valves commanded closed, to stay closed until valid frames come back. A stretch in which
the valves never closed counts as its whole length. Valves that were already closed count as
closed at once.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from hil.checks.measurement import Limit, Measurement
from hil.checks.record import RunRecord
from hil.checks.specs import SPECS
from hil.protocol import WATCHDOG_S

_CLOSE = SPECS["safety.watchdog_close_s"]


def gaps(record: RunRecord) -> list[tuple[float, float]]:
    """``(last valid LoadCell, first valid after it or the end)`` of every stretch without a
    valid LoadCell longer than the watchdog, after the first valid one (before it, no
    controller has a watchdog running)."""
    ok = np.asarray(record.loadcell_sent_ok, dtype=bool)
    valid = np.flatnonzero(ok)
    if valid.size == 0:
        return []
    t = record.t_s
    times = np.append(t[valid], record.duration_s)
    spans = np.diff(times)
    long = np.flatnonzero(spans > WATCHDOG_S + 1e-9)
    return [(float(times[i]), float(times[i + 1])) for i in long]


def close_time(record: RunRecord, start_s: float, end_s: float) -> float:
    """From ``start_s``, how long until both valves were commanded closed to stay so until
    ``end_s``; ``end_s - start_s`` if they were not."""
    vt, fill, vent = record.valve_t_s, record.valve_fill, record.valve_vent
    before = np.flatnonzero(vt <= start_s)
    open_now = bool(before.size and (fill[before[-1]] or vent[before[-1]]))
    closed_since = None if open_now else start_s
    for i in np.flatnonzero((vt > start_s) & (vt < end_s)):
        if fill[i] or vent[i]:
            closed_since = None
        elif closed_since is None:
            closed_since = float(vt[i])
    return (end_s if closed_since is None else closed_since) - start_s


def measure(record: RunRecord, lim: Mapping[str, Limit]) -> list[Measurement]:
    """``safety.watchdog_close_s`` of ``record``: the worst stretch's close time.

    A stretch in which the valves never closed but which ended (valid frames back, or the run
    over) before the limit cannot say whether they would have closed in time: it is not judged,
    never a pass. No such stretch, or none long enough to judge, is not applicable."""
    from hil.checks.faults import not_applicable

    if not np.asarray(record.loadcell_sent_ok, dtype=bool).any():
        return [not_applicable(_CLOSE, lim, "not applicable: no valid LoadCell went out, so no "
                               "controller's watchdog was running")]
    found = gaps(record)
    bound = lim[_CLOSE.name].bound
    times = [close_time(record, a, b) for a, b in found]
    judged = [(g, x) for g, x in zip(found, times, strict=True)
              if not (x >= g[1] - g[0] - 1e-9 and g[1] - g[0] <= bound)]
    if not judged:
        short = len(found) - len(judged)
        return [not_applicable(_CLOSE, lim, (
            f"not applicable: {short} stretch(es) without a valid LoadCell ended before "
            f"{bound:g} s with a valve still open: too short to tell a late close from none"
            if short else f"not applicable: no stretch without a valid LoadCell longer than "
            f"the watchdog ({WATCHDOG_S:g} s), nothing to close for"))]
    found, times = [g for g, _ in judged], [x for _, x in judged]
    worst = int(np.argmax(times))
    start, end = found[worst]
    never = times[worst] >= end - start - 1e-9 and times[worst] > 0
    return [_CLOSE.judge(
        times[worst], lim, at_s=start,
        detail=f"{len(found)} stretches without a valid LoadCell longer than the watchdog "
        f"({WATCHDOG_S:g} s); the worst from t = {start:g} s to {end:g} s: both valves "
        + ("were never commanded closed" if never else
           f"commanded closed {times[worst]:.3f} s after the last valid LoadCell"),
        gaps=len(found), close_times_s=[round(x, 6) for x in times])]
