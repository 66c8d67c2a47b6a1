"""Measurements with declared limits, in the spirit of OpenHTF's: name, value, limit, unit, outcome.

A limit is a small callable object with a ``__str__`` that goes into the report (``<= 10``); the
outcome is an enum. NaN never passes a limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any


class Outcome(StrEnum):
    """How a measurement came out."""

    PASS = "pass"
    FAIL = "fail"
    #: Reported for information, judged by no limit (e.g. stability on the estimate).
    INFO = "info"


def format_figure(value: float | None, digits: int = 4) -> str:
    """A figure for people: ``digits`` significant digits and never an exponent.

    ``n/a`` for NaN or None, ``0`` for zero, ``< 0.001`` for what is smaller but not zero (the
    float dust of simulated time: ``3.411e-08 us`` means "on time"), whole numbers with
    thousands separators from ``10**digits`` up (``352,726``).

    >>> format_figure(3.411e-08), format_figure(0.1781), format_figure(352725.9)
    ('< 0.001', '0.1781', '352,726')
    """
    if value is None or not math.isfinite(value):
        return "n/a" if value is None or math.isnan(value) else ("inf" if value > 0 else "-inf")
    if value == 0:
        return "0"
    if abs(value) < 0.001:
        return "< 0.001" if value > 0 else "> -0.001"
    if abs(value) >= 10 ** digits:
        return f"{value:,.0f}"
    text = f"{value:.{digits}g}"
    if "e" in text:  # 1000 <= |value| < 10**digits with digits < 4, or 0.001..0.0001
        return f"{value:.{max(digits - 1, 0)}f}".rstrip("0").rstrip(".")
    return text


@dataclass(frozen=True)
class Limit:
    """``value <op> bound``, with op one of ``<=`` or ``>=``."""

    op: str
    bound: float

    def __call__(self, value: float) -> bool:
        if value is None or (isinstance(value, float) and math.isnan(value)):
            return False
        # Times built as k·period + latency miss a bound of whole periods by an ulp or so:
        # 0.04999999999 s must pass ">= 0.05". A part in 10^9 is no measurable difference.
        slack = 1e-9 * max(1.0, abs(self.bound))
        return value <= self.bound + slack if self.op == "<=" else value >= self.bound - slack

    def __str__(self) -> str:
        return f"{self.op} {self.bound:g}"


def at_most(bound: float) -> Limit:
    """A limit that passes values ``<= bound``."""
    return Limit("<=", float(bound))


def at_least(bound: float) -> Limit:
    """A limit that passes values ``>= bound``."""
    return Limit(">=", float(bound))


def outcome_of(value: float, limit: Limit | None) -> Outcome:
    """INFO without a limit, else PASS if ``value`` meets it, else FAIL."""
    return Outcome.INFO if limit is None else Outcome.PASS if limit(value) else Outcome.FAIL


def _json_safe(value: Any) -> Any:
    """``value`` with every NaN or infinity, however deep, made null (JSON has neither)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    return value


@dataclass(frozen=True)
class Measurement:
    """One named check of a run.

    Attributes:
        name: dotted name, e.g. ``valves.max_opens_per_min``.
        value: the measured value (NaN where nothing could be measured).
        unit: the unit of ``value`` (``lbf``, ``s``, ``ms``, ``1/min``, ``count``, ``ratio``).
        limit: the limit it was judged by, or None for information only.
        outcome: pass, fail or info.
        at_s: when in the run the value was reached (the worst moment), if it has one.
        detail: a sentence for the failure message (which valve, which step, how it died).
    """

    name: str
    value: float
    unit: str
    limit: Limit | None
    outcome: Outcome
    at_s: float | None = None
    detail: str = ""
    extra: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def judge(
        cls,
        name: str,
        value: float,
        unit: str,
        limit: Limit | None,
        *,
        at_s: float | None = None,
        detail: str = "",
        **extra: Any,
    ) -> Measurement:
        """A measurement whose outcome is ``limit(value)`` (INFO when there is no limit)."""
        return cls(name, float(value), unit, limit, outcome_of(value, limit), at_s, detail,
                   dict(extra))

    @classmethod
    def unjudged(cls, name: str, unit: str, limit: Limit | None, why: str) -> Measurement:
        """A check that could not be judged: no value (NaN), outcome INFO, ``why`` its detail.
        It never fails a run, and never passes one either (:attr:`judged` is False)."""
        return cls(name, math.nan, unit, limit, Outcome.INFO, None, why)

    @classmethod
    def unknown_answer(
        cls, name: str, unit: str, limit: Limit | None, why: str, *, at_s: float | None = None,
        **extra: Any,
    ) -> Measurement:
        """A check whose answer the record cannot give (a hold that ended before it could fail
        settling, never settled): no value, outcome INFO, ``why`` its detail, and
        :attr:`unknown`: unlike :meth:`unjudged` (the protocol does not allow it), it stops a
        pass, as too little evidence does (:func:`hil.checks.verdict`)."""
        return cls(name, math.nan, unit, limit, Outcome.INFO, at_s, why,
                   {**extra, "unknown": True})

    @property
    def unknown(self) -> bool:
        """Whether the record could not answer this check (:meth:`unknown_answer`)."""
        return bool(self.extra.get("unknown"))

    @property
    def passed(self) -> bool:
        return self.outcome is not Outcome.FAIL

    @property
    def judged(self) -> bool:
        """Whether a limit judged it (pass or fail): not information, not a check that could
        not be judged."""
        return self.outcome is not Outcome.INFO

    def summary(self) -> str:
        """One line: ``name = value unit (limit ...) PASS``, with when and why if it failed."""
        value = format_figure(self.value, 6)
        limit = f" (limit {self.limit})" if self.limit else ""
        text = f"{self.name} = {value} {self.unit}{limit}: {self.outcome.value.upper()}"
        if self.outcome is Outcome.FAIL:
            if self.at_s is not None:
                text += f" at t = {self.at_s:.1f} s"
            if self.detail:
                text += f"; {self.detail}"
        return text

    def to_dict(self) -> dict[str, Any]:
        """The JSON form used in ``report.json``."""
        return {
            "name": self.name,
            # JSON has no NaN or infinity: a value that could not be measured is null.
            "value": self.value if math.isfinite(self.value) else None,
            "unit": self.unit,
            "limit": str(self.limit) if self.limit else None,
            "outcome": self.outcome.value,
            "at_s": self.at_s,
            "detail": self.detail,
            **({"extra": _json_safe(self.extra)} if self.extra else {}),
        }
