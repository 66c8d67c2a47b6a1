"""The bench's checks: pure functions from a :class:`RunRecord` to named measurements.

Stability is judged on the *true* plant force; the same figures on the controller's estimate are
reported as information (``estimate.*``). If the bench itself missed its schedule
(``timing.bench_schedule_error_p99_us``), the verdict is ``inconclusive``, never ``fail``: the
controller is not blamed for the bench's lateness.

Each check is declared once in :data:`SPECS` (:mod:`hil.checks.specs`: name, unit, default limit,
doc, whether it needs the plant); the default limits derive from there, and the evaluators, one
module per family (:mod:`~hil.checks.timing`, :mod:`~hil.checks.controller`,
:mod:`~hil.checks.stability_checks` for ``stability.*`` and ``estimate.*``,
:mod:`~hil.checks.evidence` for ``record.longest_judged_hold_s`` (a run with no hold that
could fail settling is inconclusive), :mod:`~hil.checks.valves`, :mod:`~hil.checks.gas`,
:mod:`~hil.checks.plant`, :mod:`~hil.checks.bus`, :mod:`~hil.checks.faults`,
:mod:`~hil.checks.failsafe` for ``safety.watchdog_close_s``), build each measurement from its spec.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from enum import StrEnum

import numpy as np

from hil.checks import (
    bus,
    controller,
    evidence,
    failsafe,
    faults,
    gas,
    plant,
    stability_checks,
    timing,
    valves,
)
from hil.checks.evidence import JUDGED_HOLD_CHECK
from hil.checks.measurement import Limit, Measurement, Outcome, at_least, at_most
from hil.checks.record import RunRecord
from hil.checks.specs import RUN_DEADBAND, SPECS, CheckSpec, FollowsDeadband, limit_bound
from hil.errors import ConfigError

__all__ = [
    "BENCH_SELF_CHECK",
    "BENCH_SELF_CHECKS",
    "DEFAULT_LIMITS",
    "JUDGED_HOLD_CHECK",
    "RECEIVE_DROPPED_CHECK",
    "RUN_DEADBAND",
    "SPECS",
    "CheckSpec",
    "FollowsDeadband",
    "Limit",
    "Measurement",
    "Outcome",
    "RunRecord",
    "Verdict",
    "at_least",
    "at_most",
    "evaluate",
    "limit_bound",
    "resolve_limits",
    "verdict",
]

#: Every judged check's default limit, from :data:`SPECS` (None: the run's own deadband). A
#: scenario's ``[limits]`` table or a test can override any of them by name with a number; the
#: direction (at most / at least) stays. Informational checks have none.
DEFAULT_LIMITS: dict[str, Limit | None] = {
    name: spec.default if isinstance(spec.default, Limit) else None
    for name, spec in SPECS.items()
    if not spec.informational
}

_FOLLOW_DEADBAND: dict[str, FollowsDeadband] = {
    name: spec.default for name, spec in SPECS.items() if isinstance(spec.default, FollowsDeadband)
}

#: The bench's own schedule: when it fails, the verdict is inconclusive, never fail.
BENCH_SELF_CHECK = "timing.bench_schedule_error_p99_us"
#: ``faults.recovery_s`` is judged by the settling limit unless given one of its own.
SETTLING, RECOVERY = "stability.max_settling_time_s", "faults.recovery_s"
#: Every check that judges the bench rather than the controller: its schedule, replies missed
#: in windows it was late for, and a gap in its LoadCells a controller's watchdog may have seen
#: (a host stall, in either clock). Any of them failed: inconclusive.
BENCH_SELF_CHECKS = frozenset({BENCH_SELF_CHECK, "timing.missed_while_bench_late",
                               "timing.loadcell_gap_max_s"})
#: Frames the receiver's socket dropped: the record is incomplete, whoever it would blame, so
#: the verdict is inconclusive whatever else failed (a missed reply may be one of them).
RECEIVE_DROPPED_CHECK = "bus.receive_dropped_frames"
#: Checks that judge the record, not the controller: passing, they pass no run by themselves.
_NOT_CONTROLLER = frozenset({RECEIVE_DROPPED_CHECK, JUDGED_HOLD_CHECK})
#: The controller's failures that already leave the bench's late windows out: they stand even
#: when some windows were the bench's.
CONTROLLER_OWN_FAILURES = frozenset({"timing.missed_replies", "controller.failures",
                                     "controller.unprompted_watchdog_closes"})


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
    limits = dict(DEFAULT_LIMITS)  # the order of SPECS, kept as the deadband's are filled in
    for name, follows in _FOLLOW_DEADBAND.items():
        limits[name] = follows.at(deadband_lbf)
    for name, bound in (overrides or {}).items():
        if name not in limits:
            raise ConfigError(
                f"no check named {name!r}; the checks are: {', '.join(sorted(limits))}",
                field=f"limits.{name}",
            )
        if isinstance(bound, bool) or not isinstance(bound, int | float) or math.isnan(bound):
            raise ConfigError(f"expected a number, got {bound!r}", field=f"limits.{name}")
        if name == RECEIVE_DROPPED_CHECK and bound != limits[name].bound:
            # A frame the receiver lost leaves the record incomplete, whatever a limit says:
            # a loosened one would pass a run judged on part of what happened.
            raise ConfigError("frames the receiver dropped always make a run inconclusive; "
                              "this limit cannot be set", field=f"limits.{name}")
        if name == JUDGED_HOLD_CHECK and not bound > 0:
            # 0 would pass a run in which the force never left the band: judged on nothing.
            raise ConfigError(f"expected a time > 0 s (the judged hold a run needs), got "
                              f"{bound!r}", field=f"limits.{name}")
        limits[name] = Limit(limits[name].op, float(bound))
    return limits


def evaluate(
    record: RunRecord,
    limits: Mapping[str, float] | None = None,
    *,
    rejected: Mapping[str, int] | None = None,
    receive_dropped: int | None = None,
) -> list[Measurement]:
    """Every check of ``record``, judged by the default limits with ``limits`` applied; with
    ``rejected`` (frames the bench rejected, by kind) also ``bus.rejected_frames``; with
    ``receive_dropped`` (frames the receiver's socket dropped, where the bus can tell:
    :mod:`hil.bus.drops`) also ``bus.receive_dropped_frames``, which is reported not judged
    instead where ``record.not_judged`` says the bus cannot tell."""
    deadband = float(np.max(record.deadband_lbf)) if record.samples else math.inf
    limits = dict(limits or {})
    if SETTLING in limits and RECOVERY not in limits:
        limits[RECOVERY] = limits[SETTLING]  # recovering from a fault is settling again
    lim = resolve_limits(limits, deadband_lbf=deadband)
    out: list[Measurement] = []
    out += timing.measure(record, lim)
    out += controller.measure(record, lim)
    out += stability_checks.measure(record, lim)
    out += evidence.measure(record, lim)
    out += stability_checks.measure_estimate(record)
    out += valves.measure(record, lim)
    out += gas.measure(record, lim)
    out += plant.measure(record, lim)
    out += faults.measure(record, lim)
    out += failsafe.measure(record, lim)
    out += bus.measure_provenance(record, lim)
    if rejected is not None:
        out += bus.measure(rejected)
    if receive_dropped is not None:
        out += bus.measure_dropped(receive_dropped, lim)
    elif RECEIVE_DROPPED_CHECK in record.not_judged:
        # A bus that cannot count its drops (slcan, a vendor driver): shown not judged, with
        # why, where a missing line would read as nothing lost.
        spec = SPECS[RECEIVE_DROPPED_CHECK]
        out.append(Measurement.unjudged(spec.name, spec.unit, lim[spec.name],
                                        record.not_judged[spec.name]))
    if record.not_judged:
        out = [Measurement.unjudged(m.name, m.unit, m.limit, record.not_judged[m.name])
               if m.name in record.not_judged else m for m in out]
    return faults.name_faults(out, record, after_s=lim[SETTLING].bound)


def verdict(
    measurements: list[Measurement], *, aborted: bool = False, incomplete: bool = False
) -> Verdict:
    """Aborted if cut short by the user; incomplete if the record does not cover the scenario
    (a run that was killed); inconclusive if the bench was late, if the receiver dropped
    frames, if the run was too short to judge the controller's stability
    (``record.longest_judged_hold_s``) or a check's answer is unknown (:attr:`Measurement.unknown`:
    a hold's settling cut off) and nothing else failed, or if no check could be judged at all
    (checks not judged never pass a run by themselves); else pass or fail."""
    if aborted:
        return Verdict.ABORTED
    if incomplete:
        return Verdict.INCOMPLETE
    failed = {m.name for m in measurements if m.outcome is Outcome.FAIL}
    if RECEIVE_DROPPED_CHECK in failed:
        return Verdict.INCONCLUSIVE
    # Replies missed in windows the bench was late for are left out of the controller's own
    # reply checks: a controller that failed those on the windows it had fails, whatever the
    # bench did elsewhere. Only a bench late throughout (its schedule) judges nothing.
    if BENCH_SELF_CHECK in failed or (failed & BENCH_SELF_CHECKS
                                      and not failed & CONTROLLER_OWN_FAILURES):
        return Verdict.INCONCLUSIVE
    # Too short to judge stability stops a pass, not a failure: what the run saw fail, failed.
    if failed - {JUDGED_HOLD_CHECK}:
        return Verdict.FAIL
    if failed or any(m.unknown for m in measurements):
        return Verdict.INCONCLUSIVE
    # The bench's own checks judge the bench, not the controller; nor does the count of frames
    # the receiver dropped (nothing dropped judges nothing), nor the length of the record.
    if not any(m.judged and m.name not in BENCH_SELF_CHECKS and m.name not in _NOT_CONTROLLER
               for m in measurements):
        return Verdict.INCONCLUSIVE
    return Verdict.PASS
