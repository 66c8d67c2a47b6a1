"""The fault checks: what the controller did while the world was broken (``safety.*`` for the
sensor, ``faults.*`` for every kind), judged on the true plant force and the commanded valves.

A run with nothing to judge (no fault window, no faulty LoadCell frame) gets each check as not
applicable: value NaN, outcome ``info``, the reason as its detail, never a pass that means
nothing. :func:`name_faults` adds the faults near a failed check to its detail, so a report says
"while valve.fill_stuck_open was active" where no controller could have helped.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from hil.checks.measurement import Limit, Measurement, Outcome
from hil.checks.record import RunRecord
from hil.checks.specs import SPECS, CheckSpec
from hil.checks.stability import all_hold_stats, holds, resolvable_error_lbf

_SENSOR = SPECS["safety.valve_open_during_sensor_fault_s"]
_RECOVERY = SPECS["faults.recovery_s"]
_ERROR = SPECS["faults.max_error_during_fault_lbf"]

NO_FAULTS = "not applicable: the run had no fault"


def not_applicable(spec: CheckSpec, lim: Mapping[str, Limit], why: str) -> Measurement:
    """``spec`` with nothing to judge: NaN, ``info``, and why."""
    return Measurement(spec.name, math.nan, spec.unit, lim[spec.name], Outcome.INFO, None, why)


def _intervals(t: np.ndarray, mask: np.ndarray, end_s: float) -> list[tuple[float, float]]:
    """The stretches ``[t_k, t_k+1)`` of consecutive samples where ``mask`` holds."""
    if not mask.any():
        return []
    edges = np.diff(np.concatenate(([False], mask, [False])).astype(np.int8))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    nxt = np.append(t[1:], end_s)
    return [(float(t[a]), float(nxt[b - 1])) for a, b in zip(starts, stops, strict=True)]


def _open_intervals(record: RunRecord) -> list[tuple[float, float]]:
    """When either valve was commanded open, from the applied commands."""
    out = []
    times, is_open = record.valve_t_s, record.valve_fill | record.valve_vent
    for i in np.flatnonzero(is_open):
        end = float(times[i + 1]) if i + 1 < times.size else record.duration_s
        out.append((float(times[i]), end))
    return out


def _overlap(a: list[tuple[float, float]], b: list[tuple[float, float]]) -> tuple[float, float]:
    """Total overlap of two interval lists, and where it first happens (NaN if never)."""
    total, first = 0.0, math.nan
    for a0, a1 in a:
        for b0, b1 in b:
            lo, hi = max(a0, b0), min(a1, b1)
            if hi > lo:
                total += hi - lo
                first = lo if math.isnan(first) else min(first, lo)
    return total, first


def _window_mask(record: RunRecord, windows) -> np.ndarray:
    mask = np.zeros(record.samples, dtype=bool)
    for w in windows:
        end = np.inf if w.end_s is None else w.end_s
        mask |= (record.t_s >= w.start_s) & (record.t_s < end)
    return mask


def measure(record: RunRecord, lim: Mapping[str, Limit]) -> list[Measurement]:
    """``safety.valve_open_during_sensor_fault_s``, ``faults.recovery_s`` and
    ``faults.max_error_during_fault_lbf`` of ``record``."""
    return [_sensor_fault(record, lim), _recovery(record, lim), _max_error(record, lim)]


def _sensor_fault(record: RunRecord, lim: Mapping[str, Limit]) -> Measurement:
    bad = record.sensor_fault | record.reading_invalid
    if not bad.any():
        return not_applicable(_SENSOR, lim, NO_FAULTS if not record.faults else
                              "not applicable: no LoadCell frame reported a fault or a value "
                              "the load cell cannot produce")
    stretches = _intervals(record.t_s, bad, record.duration_s)
    open_s, first = _overlap(stretches, _open_intervals(record))
    flagged, invalid = int(record.sensor_fault.sum()), int(record.reading_invalid.sum())
    return _SENSOR.judge(
        open_s, lim, at_s=None if math.isnan(first) else first,
        detail=f"a valve commanded open while the load cell reported a fault ({flagged} frames "
        f"with SensorFault, {invalid} with a value it cannot produce)",
        flagged_frames=flagged, invalid_frames=invalid)


def _in_band_to_stay(x: np.ndarray, lo: float, hi: float) -> int | None:
    """The first index from which ``x`` stays inside ``[lo, hi]`` to its end, None if never."""
    inside = (x >= lo) & (x <= hi)
    if not inside.size or not inside[-1]:
        return None
    outside = np.flatnonzero(~inside)
    return int(outside[-1]) + 1 if outside.size else 0


def _recovery(record: RunRecord, lim: Mapping[str, Limit]) -> Measurement:
    """After each window that ends inside the run: the time from its end until the true force
    is in band to stay, until the hold ends or the next fault begins."""
    if not record.faults:
        return not_applicable(_RECOVERY, lim, NO_FAULTS)
    t, force = record.t_s, record.force_true_lbf
    tolerance = resolvable_error_lbf(record)
    starts = sorted(w.start_s for w in record.faults)
    worst, worst_at, worst_text, judged, short = -math.inf, None, "", [], []
    limit = lim[_RECOVERY.name].bound
    for w in record.faults:
        if w.end_s is None or w.end_s >= record.duration_s:
            continue
        begin = int(np.searchsorted(t, w.end_s, side="left"))
        if begin >= record.samples:
            continue
        hold = next(h for h in holds(record) if h.start <= begin < h.stop)
        later = [s for s in starts if s >= w.end_s]
        stop = hold.stop
        if later:
            stop = min(stop, int(np.searchsorted(t, later[0], side="left")))
        if stop <= begin:
            continue
        lo = hold.setpoint_lbf - hold.deadband_lbf - tolerance
        hi = hold.setpoint_lbf + hold.deadband_lbf + tolerance
        settled = _in_band_to_stay(force[begin:stop], lo, hi)
        end_t = float(t[stop - 1]) + record.sample_period_s
        if settled is None:
            if end_t - w.end_s < limit:
                # Out of the band when the stretch ended, but it ended before the limit: no
                # verdict either way for this window (a pass here would be a guess).
                short.append(w.spec())
                continue
            # Never back: a lower bound, one sample past what it had (beyond the limit).
            took = end_t - w.end_s + record.sample_period_s
        else:
            took = max(float(t[begin + settled]) - w.end_s, 0.0)
        judged.append(w.spec())
        if took > worst:
            worst, worst_at = took, w.end_s
            worst_text = (f"after {w.spec()} ended at t = {w.end_s:g} s, the true force "
                          + ("had not come back into the band to stay when "
                             + ("the next fault began" if later and stop < hold.stop else
                                "the setpoint changed" if hold.stop < record.samples else
                                "the run ended")
                             + f", {end_t - w.end_s:.1f} s later (the value is a lower bound)"
                             if settled is None else "came back into the band to stay")
                          + (f" (within ± {tolerance:.2f} lbf beyond it, what the load cell "
                             "resolves)" if tolerance > 0 else ""))
    if not judged:
        why = ("not applicable: no fault window ended inside the run (one that lasts to the "
               "end has nothing to recover from)")
        if short:
            why = (f"not applicable: after {', '.join(short)} the true force was still out of "
                   f"the band when the setpoint changed, the next fault began or the run ended, "
                   f"less than the {limit:g} s limit later")
        return not_applicable(_RECOVERY, lim, why)
    return _RECOVERY.judge(worst, lim, at_s=worst_at, detail=worst_text, windows=judged,
                           **({"not_judged": short} if short else {}))


def _max_error(record: RunRecord, lim: Mapping[str, Limit]) -> Measurement:
    """How far the true force went beyond the band while any fault was active. A hold's
    approach before it first entered the band is not counted for as long as settling allows
    (a healthy controller may take that long); a fault that keeps the force out longer is."""
    if not record.faults:
        return not_applicable(_ERROR, lim, NO_FAULTS)
    during = _window_mask(record, record.faults)
    counted = during.copy()
    allowed = round(lim["stability.max_settling_time_s"].bound / record.sample_period_s)
    for s in all_hold_stats(record, record.force_true_lbf, settle_tolerance_lbf=0.0):
        entered = s.hold.stop if s.entered_at is None else s.entered_at
        counted[s.hold.start:min(entered, s.hold.start + allowed)] = False
    if not during.any():
        return not_applicable(_ERROR, lim, "not applicable: no sample fell inside a fault "
                              "window")
    if not counted.any():  # a 0.0 here would be a pass that judged nothing
        return not_applicable(_ERROR, lim, "not applicable: every faulted sample fell inside a "
                              "hold's approach to a new setpoint (before the force first "
                              "entered the band, within the settling limit)")
    beyond = np.maximum(np.abs(record.force_true_lbf - record.setpoint_lbf)
                        - record.deadband_lbf, 0.0)
    beyond = np.where(counted, np.nan_to_num(beyond, nan=0.0), 0.0)
    i = int(np.argmax(beyond))
    active = [w.kind for w in record.faults if w.active(float(record.t_s[i]))]
    return _ERROR.judge(
        float(beyond[i]), lim, at_s=float(record.t_s[i]) if beyond[i] > 0 else None,
        detail=f"true force beyond the band while {'+'.join(active) or 'a fault'} was active"
        if beyond[i] > 0 else "the true force stayed in the band during the faults")


def name_faults(measurements: list[Measurement], record: RunRecord,
                after_s: float) -> list[Measurement]:
    """Each failed measurement with the faults that may explain it in its detail and as
    ``extra["faults"]``: those active at its time, or ended at most ``after_s`` before it (every
    fault of the run for a figure without a time). Unchanged for a run without faults."""
    if not record.faults:
        return measurements
    out = []
    for m in measurements:
        if m.outcome is Outcome.FAIL:
            near = [w for w in record.faults if m.at_s is None or (
                w.start_s <= m.at_s < (math.inf if w.end_s is None else w.end_s + after_s))]
            if near:
                named = ", ".join(w.spec() for w in near)
                m = Measurement(m.name, m.value, m.unit, m.limit, m.outcome, m.at_s,
                                f"{m.detail}; faults: {named}" if m.detail
                                else f"faults: {named}",
                                {**m.extra, "faults": [w.spec() for w in near]})
        out.append(m)
    return out
