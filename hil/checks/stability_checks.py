"""The stability checks (``stability.*``) on the true plant force, and the same figures on the
controller's estimate (``estimate.*``, for information), from the hold statistics of
:mod:`hil.checks.stability`.

A run is cut into holds; each figure is the worst hold's.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import NamedTuple

import numpy as np

from hil.checks.measurement import Limit, Measurement
from hil.checks.record import RunRecord
from hil.checks.specs import SPECS, CheckSpec
from hil.checks.stability import all_hold_stats, resolvable_error_lbf, rms_error_lbf


class HoldChecks(NamedTuple):
    """The five hold figures of one force signal, by spec, and how a detail names the signal."""

    overshoot: CheckSpec
    settling: CheckSpec
    in_band: CheckSpec
    rms: CheckSpec
    limit_cycle: CheckSpec
    what: str


ON_TRUE_FORCE = HoldChecks(
    SPECS["stability.max_overshoot_lbf"], SPECS["stability.max_settling_time_s"],
    SPECS["stability.min_time_in_band"], SPECS["stability.rms_error_lbf"],
    SPECS["stability.limit_cycle_segments"], "true force")
ON_ESTIMATE = HoldChecks(
    SPECS["estimate.max_overshoot_lbf"], SPECS["estimate.max_settling_time_s"],
    SPECS["estimate.min_time_in_band"], SPECS["estimate.rms_error_lbf"],
    SPECS["estimate.limit_cycle_segments"], "controller's estimate")


def measure(record: RunRecord, lim: Mapping[str, Limit]) -> list[Measurement]:
    """The ``stability.*`` checks on the true force, judged by the resolved limits ``lim``
    (none for a run without a hold)."""
    # Settling allows for what the load cell resolves: the controller sees only its sensor.
    return measure_holds(record, record.force_true_lbf, ON_TRUE_FORCE, lim,
                         settle_tolerance_lbf=resolvable_error_lbf(record))


def measure_estimate(record: RunRecord) -> list[Measurement]:
    """The ``estimate.*`` figures (information), none if the controller reported no estimate."""
    if np.all(np.isnan(record.estimate_lbf)):
        return []
    # The estimate is what the controller acts on: nothing to resolve.
    return measure_holds(record, record.estimate_lbf, ON_ESTIMATE, {}, settle_tolerance_lbf=0.0)


def measure_holds(
    record: RunRecord,
    force: np.ndarray,
    checks: HoldChecks,
    lim: Mapping[str, Limit],
    *,
    settle_tolerance_lbf: float,
) -> list[Measurement]:
    """``checks`` on the holds of ``force``, settled within the band widened by
    ``settle_tolerance_lbf``; an informational spec is judged by no limit."""
    stats = all_hold_stats(record, force, settle_tolerance_lbf=settle_tolerance_lbf)
    if not stats:
        return []
    period = record.sample_period_s
    t = record.t_s
    what = checks.what
    worst_over = max(stats, key=lambda s: s.overshoot_lbf)
    settle = [
        ((s.settled_at if s.settled_at is not None else s.hold.stop) - s.hold.start) * period
        for s in stats
    ]
    limit = lim.get(checks.settling.name)
    # A hold that never settled and ended within the limit could not fail it: its settling time
    # is unknown, not its length. Judged only if another hold failed anyway.
    cut = [k for k, s in enumerate(stats)
           if s.settled_at is None and limit is not None and limit(settle[k])]
    # One of them that never even entered the band has no time in band after entry either:
    # the run was cut before it could (a time in band of 0 would fail what was never judged).
    unentered = {k for k in cut if stats[k].entered_at is None}
    in_band = [s.time_in_band for s in stats]
    banded = [k for k in range(len(stats)) if k not in unentered]
    worst_band = min(banded, key=lambda k: in_band[k]) if banded else None
    cycling = [s for s in stats if s.limit_cycle]
    rms = rms_error_lbf(record, force, stats)

    def step_text(s) -> str:
        return (f"hold at {s.hold.setpoint_lbf:g} ± {s.hold.deadband_lbf:g} lbf from "
                f"t = {t[s.hold.start]:.1f} s")

    def settling() -> Measurement:
        detail = (f"{what} into the band to stay"
                  + (f" (within ± {settle_tolerance_lbf:.2f} lbf beyond it, what the load cell "
                     "resolves in 15 s)" if settle_tolerance_lbf > 0 else ""))
        spec = checks.settling
        known = [k for k in range(len(stats)) if k not in cut]
        worst = max(known, key=lambda k: settle[k]) if known else None
        if worst is not None and (not cut or not spec.judge(settle[worst], lim).passed):
            return spec.judge(
                settle[worst], lim, at_s=float(t[stats[worst].hold.start]),
                detail=f"{detail}, {step_text(stats[worst])}"
                + ("" if stats[worst].settled_at is not None else " (never settled)"))
        first = stats[cut[0]]
        return Measurement.unknown_answer(
            spec.name, spec.unit, limit, at_s=float(t[first.hold.start]),
            why=f"settling unknown: the {step_text(first)} never settled and ended after "
            f"{settle[cut[0]]:g} s, within the limit ({limit}), so it could not fail it"
            + (f" ({len(cut)} such holds)" if len(cut) > 1 else "")
            + ("" if worst is None else
               f"; the other holds' worst: {settle[worst]:g} s, {step_text(stats[worst])}")
            + "; the run is inconclusive unless another check failed",
            unsettled_holds=len(cut))

    return [
        checks.overshoot.judge(
            worst_over.overshoot_lbf, lim,
            at_s=None if worst_over.overshoot_at is None else float(t[worst_over.overshoot_at]),
            detail=f"{what} beyond the band in the {step_text(worst_over)}"),
        settling(),
        checks.in_band.judge(
            in_band[worst_band], lim, at_s=float(t[stats[worst_band].hold.start]),
            detail=f"fraction of the {step_text(stats[worst_band])} with the {what} in band "
            "after first entering it")
        if worst_band is not None else Measurement.unknown_answer(
            checks.in_band.name, checks.in_band.unit, lim.get(checks.in_band.name),
            at_s=float(t[stats[min(unentered)].hold.start]),
            why=f"time in band unknown: the {step_text(stats[min(unentered)])} never entered "
            "the band and ended within the settling limit; the run is inconclusive unless "
            "another check failed"),
        checks.rms.judge(rms, lim, detail=f"{what} − setpoint while holding"),
        checks.limit_cycle.judge(
            len(cycling), lim,
            at_s=float(t[cycling[0].hold.start]) if cycling else None,
            detail=(f"{step_text(cycling[0])} oscillates: {cycling[0].alternating_exits} "
                    f"alternating band exits, {cycling[0].reversals} fill↔vent reversals, "
                    f"peak at {cycling[0].peak_hz:.2f} Hz") if cycling else "",
            peak_hz=[s.peak_hz for s in cycling]),
    ]
