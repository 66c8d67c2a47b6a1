"""The controller's health: how it failed, if it did (``controller.failures``)."""

from __future__ import annotations

from collections.abc import Mapping

from hil.checks.measurement import Limit, Measurement
from hil.checks.record import RunRecord
from hil.checks.specs import SPECS

_FAILURES = SPECS["controller.failures"]


def measure(record: RunRecord, lim: Mapping[str, Limit]) -> list[Measurement]:
    """``controller.failures`` of ``record``: when and how the controller died, hung or was cut
    off."""
    failures = record.controller_failures
    return [_FAILURES.judge(len(failures), lim, at_s=failures[0][0] if failures else None,
                            detail="; ".join(how for _, how in failures))]
