"""The bench's checks: pure functions from a :class:`RunRecord` to named measurements.

Stability is judged on the *true* plant force; the same figures on the controller's estimate are
reported as information (``estimate.*``). If the bench itself missed its schedule
(``timing.bench_schedule_error_p99_us``), the verdict is ``inconclusive``, never ``fail``: the
controller is not blamed for the bench's lateness.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from enum import StrEnum

import numpy as np

from hil.checks.measurement import Limit, Measurement, Outcome, at_least, at_most
from hil.checks.record import RunRecord
from hil.checks.stability import all_hold_stats, rms_error_lbf
from hil.errors import ConfigError

__all__ = [
    "DEFAULT_LIMITS",
    "Limit",
    "Measurement",
    "Outcome",
    "RunRecord",
    "Verdict",
    "evaluate",
    "verdict",
]

#: Every check's default limit. A scenario's ``[limits]`` table or a test can override any of
#: them by name with a number; the direction (at most / at least) stays.
DEFAULT_LIMITS: dict[str, Limit | None] = {
    "timing.response_latency_p99_ms": at_most(50.0),
    "timing.missed_replies": at_most(0),
    "timing.counter_mismatches": at_most(0),
    "timing.heartbeat_period_max_s": at_most(1.5),
    "timing.bench_schedule_error_p99_us": at_most(1000.0),
    "controller.failures": at_most(0),
    "stability.max_overshoot_lbf": at_most(1.0),
    "stability.max_settling_time_s": at_most(15.0),
    "stability.min_time_in_band": at_least(0.9),
    # None: the run's own deadband (a wider band allows a larger error while holding).
    "stability.rms_error_lbf": None,  # type: ignore[dict-item]
    "stability.limit_cycle_segments": at_most(0),
    "valves.interlock_violations": at_most(0),
    "valves.max_opens_per_min": at_most(10.0),
    "valves.min_on_time_s": at_least(0.05),
    "valves.duty_cycle": at_most(0.5),
    "gas.waste_ratio": at_most(2.0),
    "gas.cylinder_remaining_fraction": at_least(0.1),
    "plant.off_bottom_s": at_most(0.0),
}

BENCH_SELF_CHECK = "timing.bench_schedule_error_p99_us"


class Verdict(StrEnum):
    """The run's overall outcome (and the CLI's exit code: 0, 1, 2, 130, 4)."""

    PASS = "pass"
    FAIL = "fail"
    INCONCLUSIVE = "inconclusive"
    ABORTED = "aborted"
    #: The record does not cover its scenario: the run was killed, or its files are cut short.
    INCOMPLETE = "incomplete"


def resolve_limits(
    overrides: Mapping[str, float] | None = None, *, deadband_lbf: float = math.inf
) -> dict[str, Limit]:
    """The default limits with ``overrides`` (name → bound) applied; limits that follow the
    run's deadband take ``deadband_lbf``.

    Raises:
        ConfigError: for a name that is no check, or a bound that is not a number.
    """
    limits = {
        name: limit if limit is not None else at_most(deadband_lbf)
        for name, limit in DEFAULT_LIMITS.items()
    }
    for name, bound in (overrides or {}).items():
        if name not in limits:
            raise ConfigError(
                f"no check named {name!r}; the checks are: {', '.join(sorted(limits))}",
                field=f"limits.{name}",
            )
        if isinstance(bound, bool) or not isinstance(bound, int | float) or math.isnan(bound):
            raise ConfigError(f"expected a number, got {bound!r}", field=f"limits.{name}")
        limits[name] = Limit(limits[name].op, float(bound))
    return limits


def evaluate(
    record: RunRecord,
    limits: Mapping[str, float] | None = None,
    *,
    rejected: Mapping[str, int] | None = None,
) -> list[Measurement]:
    """Every check of ``record``, judged by the default limits with ``limits`` applied; with
    ``rejected`` (frames the bench rejected, by kind) also ``bus.rejected_frames``."""
    deadband = float(np.max(record.deadband_lbf)) if record.samples else math.inf
    lim = resolve_limits(limits, deadband_lbf=deadband)
    out: list[Measurement] = []
    out += _timing(record, lim)
    out += _stability(record, record.force_true_lbf, "stability", lim)
    if not np.all(np.isnan(record.estimate_lbf)):
        out += _stability(record, record.estimate_lbf, "estimate", None)
    out += _valves(record, lim)
    out += _gas(record, lim)
    off_s = float(np.count_nonzero(record.off_bottom)) * record.sample_period_s
    first_off = _first_time(record, record.off_bottom)
    out.append(Measurement.judge("plant.off_bottom_s", off_s, "s", lim["plant.off_bottom_s"],
                                 at_s=first_off, detail="the vehicle lifted off the seabed"
                                 if off_s else ""))
    if rejected is not None:
        out.append(Measurement.judge(
            "bus.rejected_frames", sum(rejected.values()), "count", None,
            detail=", ".join(f"{k}: {v}" for k, v in sorted(rejected.items()))))
    return out


def verdict(
    measurements: list[Measurement], *, aborted: bool = False, incomplete: bool = False
) -> Verdict:
    """Aborted if cut short by the user; incomplete if the record does not cover the scenario
    (a run that was killed); inconclusive if the bench was late; else pass or fail."""
    if aborted:
        return Verdict.ABORTED
    if incomplete:
        return Verdict.INCOMPLETE
    failed = {m.name for m in measurements if m.outcome is Outcome.FAIL}
    if BENCH_SELF_CHECK in failed:
        return Verdict.INCONCLUSIVE
    return Verdict.FAIL if failed else Verdict.PASS


def _first_time(record: RunRecord, mask: np.ndarray) -> float | None:
    return float(record.t_s[int(np.argmax(mask))]) if mask.any() else None


def _timing(record: RunRecord, lim: dict[str, Limit]) -> list[Measurement]:
    latency = record.latency_s[~np.isnan(record.latency_s)]
    p99 = float(np.percentile(latency, 99)) * 1e3 if latency.size else math.nan
    worst = int(np.nanargmax(record.latency_s)) if latency.size else None
    missed = np.isnan(record.latency_s)
    out = [
        Measurement.judge("timing.response_latency_p99_ms", p99, "ms",
                          lim["timing.response_latency_p99_ms"],
                          at_s=None if worst is None else float(record.t_s[worst]),
                          detail="LoadCell sent → its ValveCmd received"),
        Measurement.judge("timing.missed_replies", int(missed.sum()), "count",
                          lim["timing.missed_replies"], at_s=_first_time(record, missed),
                          detail="LoadCell frames that got no ValveCmd echoing their counter"),
        Measurement.judge("timing.counter_mismatches", record.counter_mismatches, "count",
                          lim["timing.counter_mismatches"],
                          detail="ValveCmd frames echoing a counter the bench was not waiting for"),
    ]
    beats = np.concatenate(([0.0], record.heartbeat_t_s, [record.duration_s]))
    gaps = np.diff(beats)
    gap_at = float(beats[int(np.argmax(gaps))]) if gaps.size else None
    out.append(Measurement.judge(
        "timing.heartbeat_period_max_s", float(gaps.max()) if gaps.size else math.nan, "s",
        lim["timing.heartbeat_period_max_s"], at_s=gap_at,
        detail="longest time without a ControllerStatus (from the start, to the end)"))
    schedule = record.schedule_error_s[~np.isnan(record.schedule_error_s)]
    sched_p99 = float(np.percentile(np.abs(schedule), 99)) * 1e6 if schedule.size else 0.0
    out.append(Measurement.judge(
        BENCH_SELF_CHECK, sched_p99, "us", lim[BENCH_SELF_CHECK],
        detail="simulated clock: the bench cannot be late" if record.clock == "fast"
        else "the bench's own LoadCell send time against its deadline"))
    failures = record.controller_failures
    out.append(Measurement.judge(
        "controller.failures", len(failures), "count", lim["controller.failures"],
        at_s=failures[0][0] if failures else None,
        detail="; ".join(how for _, how in failures)))
    return out


def _stability(
    record: RunRecord, force: np.ndarray, prefix: str, lim: dict[str, Limit] | None
) -> list[Measurement]:
    def limit(name: str) -> Limit | None:
        return None if lim is None else lim[f"stability.{name}"]

    stats = all_hold_stats(record, force)
    period = record.sample_period_s
    t = record.t_s
    what = "true force" if prefix == "stability" else "controller's estimate"
    if not stats:
        return []
    worst_over = max(stats, key=lambda s: s.overshoot_lbf)
    settle = [
        ((s.settled_at if s.settled_at is not None else s.hold.stop) - s.hold.start) * period
        for s in stats
    ]
    worst_settle = int(np.argmax(settle))
    in_band = [s.time_in_band for s in stats]
    worst_band = int(np.argmin(in_band))
    cycling = [s for s in stats if s.limit_cycle]
    rms = rms_error_lbf(record, force, stats)

    def step_text(s) -> str:
        return (f"hold at {s.hold.setpoint_lbf:g} ± {s.hold.deadband_lbf:g} lbf from "
                f"t = {t[s.hold.start]:.1f} s")

    return [
        Measurement.judge(
            f"{prefix}.max_overshoot_lbf", worst_over.overshoot_lbf, "lbf",
            limit("max_overshoot_lbf"),
            at_s=None if worst_over.overshoot_at is None else float(t[worst_over.overshoot_at]),
            detail=f"{what} beyond the band in the {step_text(worst_over)}"),
        Measurement.judge(
            f"{prefix}.max_settling_time_s", settle[worst_settle], "s",
            limit("max_settling_time_s"), at_s=float(t[stats[worst_settle].hold.start]),
            detail=f"{what} into the band to stay, {step_text(stats[worst_settle])}"
            + ("" if stats[worst_settle].settled_at is not None else " (never settled)")),
        Measurement.judge(
            f"{prefix}.min_time_in_band", in_band[worst_band], "ratio",
            limit("min_time_in_band"), at_s=float(t[stats[worst_band].hold.start]),
            detail=f"fraction of the {step_text(stats[worst_band])} with the {what} in band "
            "after first entering it"),
        Measurement.judge(
            f"{prefix}.rms_error_lbf", rms, "lbf", limit("rms_error_lbf"),
            detail=f"{what} − setpoint while holding"),
        Measurement.judge(
            f"{prefix}.limit_cycle_segments", len(cycling), "count",
            limit("limit_cycle_segments"),
            at_s=float(t[cycling[0].hold.start]) if cycling else None,
            detail=(f"{step_text(cycling[0])} oscillates: {cycling[0].alternating_exits} "
                    f"alternating band exits, {cycling[0].reversals} fill↔vent reversals, "
                    f"peak at {cycling[0].peak_hz:.2f} Hz") if cycling else "",
            peak_hz=[s.peak_hz for s in cycling]),
    ]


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


def _valves(record: RunRecord, lim: dict[str, Limit]) -> list[Measurement]:
    both = record.valve_fill & record.valve_vent
    out = [Measurement.judge(
        "valves.interlock_violations", int(both.sum()), "count",
        lim["valves.interlock_violations"],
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
    out.append(Measurement.judge(
        "valves.max_opens_per_min", worst_rate, "1/min", lim["valves.max_opens_per_min"],
        at_s=rate_at, detail=f"{rate_valve} valve openings in the busiest 60 s window"
        if rate_valve else "", fill_opens=int(_valve_intervals(record, record.valve_fill)[0].size),
        vent_opens=int(_valve_intervals(record, record.valve_vent)[0].size)))
    out.append(Measurement.judge(
        "valves.min_on_time_s", shortest if math.isfinite(shortest) else math.inf, "s",
        lim["valves.min_on_time_s"], at_s=short_at,
        detail=f"shortest {short_valve} valve opening" if short_valve else "no valve opened"))
    busiest = max(duty, key=duty.get)
    out.append(Measurement.judge(
        "valves.duty_cycle", duty[busiest], "ratio", lim["valves.duty_cycle"],
        detail=f"{busiest} valve open for this fraction of the run", **duty))
    return out


def _gas(record: RunRecord, lim: dict[str, Limit]) -> list[Measurement]:
    used_kg = record.initial_cylinder_air_kg - record.final_cylinder_air_kg
    # The ideal: just the air each step's new buoyancy needs, never venting any of it.
    required_lbf = record.wet_weight_lbf - record.setpoint_lbf
    change = np.flatnonzero(np.diff(required_lbf) != 0) + 1
    starts = np.concatenate(([0], change))
    need_kg = required_lbf[starts] * record.air_per_buoyancy_kg_per_lbf[starts]
    previous = np.concatenate(
        ([record.initial_buoyancy_lbf * record.air_per_buoyancy_kg_per_lbf[0]], need_kg[:-1])
    )
    ideal_kg = float(np.sum(np.maximum(need_kg - previous, 0.0)))
    floor_kg = float(record.air_per_buoyancy_kg_per_lbf[0])  # 1 lbf worth, against 0/0
    ratio = used_kg / max(ideal_kg, floor_kg)
    remaining = record.final_cylinder_air_kg / record.initial_cylinder_air_kg
    return [
        Measurement.judge("gas.waste_ratio", ratio, "ratio", lim["gas.waste_ratio"],
                          detail=f"{used_kg * 1e3:.1f} g of air used for an ideal "
                          f"{ideal_kg * 1e3:.1f} g", used_g=used_kg * 1e3, ideal_g=ideal_kg * 1e3),
        Measurement.judge("gas.cylinder_remaining_fraction", remaining, "ratio",
                          lim["gas.cylinder_remaining_fraction"],
                          detail="air left in the supply cylinder"),
    ]
