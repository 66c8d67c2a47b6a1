"""What a HIL test holds in its hands: :class:`HilResult`, :class:`CheckedMeasurement`, and the
per-test list of checks (:class:`TestChecks`) that goes into the JUnit XML and the summaries.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

from hil.checks import Limit, Measurement, Outcome, RunRecord, Verdict, at_least, at_most
from hil.runner.run import RunResult

#: ``item.user_properties`` names: ``hil:<check>`` for the first run of a test, ``hil[2]:<check>``
#: for its second, ...; ``hil:run`` describes the run itself, ``hil:passed`` and ``hil:info`` its
#: passing and information-only checks in one line each.
PROPERTY_PREFIX = "hil"
#: The run's own properties (no check is named so: check names have a dot).
RUN, PASSED, INFO = "run", "passed", "info"
#: Between two ``name=value`` items of ``hil:passed`` and ``hil:info``.
SEPARATOR = "; "


@dataclass(frozen=True, repr=False)
class CheckedMeasurement(Measurement):
    """A :class:`~hil.checks.Measurement` that is true when it passed and prints as its summary,
    so ``assert result.check("valves.max_opens_per_min", at_most=5)`` fails with a message that
    names the check, its value, its limit and when in the run it happened."""

    @classmethod
    def of(cls, m: Measurement) -> CheckedMeasurement:
        return m if isinstance(m, cls) else cls(**{f.name: getattr(m, f.name)
                                                   for f in dataclasses.fields(Measurement)})

    def __bool__(self) -> bool:
        return self.passed

    def __repr__(self) -> str:
        return self.summary()


def limit_from(
    at_most_: float | None, at_least_: float | None, where: str
) -> Limit | None:
    """The limit of ``check(..., at_most=, at_least=)``; None if neither is given."""
    if at_most_ is not None and at_least_ is not None:
        raise TypeError(f"{where}: give at_most or at_least, not both")
    bound = at_most_ if at_most_ is not None else at_least_
    if bound is None:
        return None
    if isinstance(bound, bool) or not isinstance(bound, int | float) or math.isnan(bound):
        raise TypeError(f"{where}: the bound must be a number, got {bound!r}")
    return at_most(bound) if at_most_ is not None else at_least(bound)


def rejudge(m: Measurement, limit: Limit) -> CheckedMeasurement:
    """``m`` judged again by ``limit`` (the value and when it happened stay)."""
    return CheckedMeasurement.of(
        Measurement.judge(m.name, m.value, m.unit, limit, at_s=m.at_s, detail=m.detail,
                          **m.extra))


def measurement_json(m: Measurement) -> str:
    """A check as one JUnit property value: JSON with name, value, limit, unit, outcome."""
    d = m.to_dict()
    return json.dumps({k: d.get(k) for k in ("name", "value", "limit", "unit", "outcome", "at_s",
                                             "detail")}, ensure_ascii=False)


def in_full(m: Measurement) -> bool:
    """Whether a check is written as a property of its own, in full: one that failed, one
    with a limit that could not be judged (no value), or one whose answer the record could not
    give (:attr:`Measurement.unknown`, limit or not). Those say why a run failed or was
    inconclusive; the passing ones and information go into one compact line each."""
    return m.outcome is Outcome.FAIL or m.unknown or (m.limit is not None and not m.judged) or (
        m.limit is not None and not math.isfinite(m.value))


def name_value(m: Measurement) -> str:
    """``name=value`` of a compact line: the value to 6 significant digits (``nan`` if none);
    the unit, limit and when are in the run's ``report.json``."""
    return f"{m.name}={m.value:.6g}"


def parse_name_values(text: str) -> list[tuple[str, float]]:
    """The ``(name, value)`` pairs of a compact ``hil:passed`` or ``hil:info`` line."""
    out = []
    for item in text.split(SEPARATOR) if text else ():
        name, _, value = item.rpartition("=")
        out.append((name, float(value)))
    return out


@dataclass
class RunEntry:
    """One run of a test: what it was and how each check came out (overrides included)."""

    index: int
    label: str
    description: str
    out_dir: Path | None
    verdict: str
    checks: dict[str, Measurement] = field(default_factory=dict)

    @property
    def prefix(self) -> str:
        return PROPERTY_PREFIX if self.index == 1 else f"{PROPERTY_PREFIX}[{self.index}]"

    def properties(self) -> list[tuple[str, str]]:
        """The run's JUnit properties: ``run`` (what it was, its verdict, its folder and
        ``report.json``, how many checks came out how), each failed or unjudged check in full
        (:func:`in_full`), then the passing checks and the information as ``name=value``
        lines. Every check of the run with its unit, limit and when is in ``report.json``."""
        full = [m for m in self.checks.values() if in_full(m)]
        passed = [m for m in self.checks.values() if not in_full(m) and m.outcome is Outcome.PASS]
        info = [m for m in self.checks.values() if not in_full(m) and m.outcome is Outcome.INFO]
        report = self.out_dir / "report.json" if self.out_dir is not None else None
        counts = {"checks": len(self.checks), "failed": sum(m.outcome is Outcome.FAIL
                                                            for m in full),
                  "not_judged": sum(m.outcome is not Outcome.FAIL for m in full),
                  "passed": len(passed), "info": len(info)}
        out = [(f"{self.prefix}:{RUN}", json.dumps({
            "run": self.label, "description": self.description, "verdict": self.verdict,
            "out_dir": str(self.out_dir) if self.out_dir else None,
            "report": str(report) if report is not None and report.is_file() else None,
            **counts}, ensure_ascii=False))]
        out += [(f"{self.prefix}:{m.name}", measurement_json(m)) for m in full]
        for key, group in ((PASSED, passed), (INFO, info)):
            if group:
                out.append((f"{self.prefix}:{key}", SEPARATOR.join(map(name_value, group))))
        return out


class TestChecks:
    """Every check of one test, in order: the runs of ``hil_run`` and ``hil_measure``'s own."""

    __test__ = False  # not a test class, whatever its name

    def __init__(self) -> None:
        self.runs: list[RunEntry] = []
        self.own = RunEntry(1, "", "the test's own measurements", None, "")
        self._flushed: dict[str, str] = {}

    def add_run(self, label: str, description: str, result: RunResult) -> RunEntry:
        entry = RunEntry(len(self.runs) + 1, label, description, result.out_dir,
                         result.verdict.value, {m.name: m for m in result.measurements})
        self.runs.append(entry)
        return entry

    def add_own(self, m: Measurement) -> None:
        name, n = m.name, 2
        while name in self.own.checks or name in (RUN, PASSED, INFO):
            name, n = f"{m.name}#{n}", n + 1
        self.own.checks[name] = m

    def properties(self) -> list[tuple[str, str]]:
        """``(name, value)`` pairs for ``item.user_properties``: each run's
        (:meth:`RunEntry.properties`), then the test's own measurements."""
        out = []
        for run in self.runs:
            out += run.properties()
        # The test's own measurements are few and its own: each in full.
        out += [(f"{PROPERTY_PREFIX}:{name}", measurement_json(m))
                for name, m in self.own.checks.items()]
        return out

    def flush(self, user_properties: list[tuple[str, object]]) -> None:
        """Bring ``user_properties`` up to date: new checks appended, re-judged ones replaced."""
        now = dict(self.properties())
        gone = {name for name in self._flushed if name not in now}  # re-judged to pass
        for name, value in now.items():
            if self._flushed.get(name) == value:
                continue
            if name in self._flushed:
                gone.add(name)
        if gone:
            user_properties[:] = [(n, v) for n, v in user_properties if n not in gone]
        for name, value in now.items():
            if self._flushed.get(name) != value:
                user_properties.append((name, value))
        self._flushed = now


class HilResult:
    """One bench run as a test sees it: the verdict, the checks, the record and the files.

    Attributes:
        raw: the :class:`hil.runner.run.RunResult` underneath.
        label: ``<scenario>-<controller>-<deadband>lbf-seed<N>``: also the artefact folder's name.
        description: the run in words, for messages.
    """

    def __init__(self, raw: RunResult, label: str, description: str, entry: RunEntry):
        self.raw = raw
        self.label = label
        self.description = description
        self._entry = entry

    # -- what the run was ------------------------------------------------------------------

    @property
    def verdict(self) -> Verdict:
        return self.raw.verdict

    @property
    def passed(self) -> bool:
        """True if the run's verdict is pass (by the run's own limits)."""
        return self.raw.passed

    @property
    def measurements(self) -> list[Measurement]:
        return self.raw.measurements

    @property
    def record(self) -> RunRecord:
        """The run's arrays: ``t_s``, ``setpoint_lbf``, ``force_true_lbf``, ``estimate_lbf``, ..."""
        return self.raw.loop.record

    @property
    def report(self) -> dict[str, Any]:
        """The ``report.json`` document."""
        return self.raw.report

    @property
    def out_dir(self) -> Path | None:
        """The folder with ``report.json``, ``trace.csv`` and the bus log."""
        return self.raw.out_dir

    # -- judging ---------------------------------------------------------------------------

    def check(
        self, name: str, *, at_most: float | None = None, at_least: float | None = None
    ) -> CheckedMeasurement:
        """The check ``name``, judged again by ``at_most`` or ``at_least`` if one is given.

        The re-judged check replaces the run's in the test's JUnit properties and summaries.
        The result is true when the check passed and prints as its summary, so
        ``assert result.check(name, at_most=...)`` says what broke.

        Raises:
            KeyError: no check of that name (the message lists them).
            TypeError: both bounds given, or a bound that is not a number.
        """
        m = self.raw.check(name)
        limit = limit_from(at_most, at_least, f"check({name!r})")
        checked = CheckedMeasurement.of(m) if limit is None else rejudge(m, limit)
        self._entry.checks[name] = checked
        return checked

    def failures(self) -> list[Measurement]:
        """The checks that failed, overrides by :meth:`check` included."""
        return [m for m in self._entry.checks.values() if m.outcome is Outcome.FAIL]

    def summary(self) -> str:
        """The run, its verdict and every failed check with its value, limit, unit and when."""
        lines = [f"{self.description}: verdict {self.verdict.value}"]
        lines += [f"  {m.summary()}" for m in self.failures()]
        if self.out_dir:
            lines.append(f"  files: {self.out_dir}")
        return "\n".join(lines)

    def __repr__(self) -> str:
        failed = len(self.raw.failures())
        return f"<HilResult {self.label}: {self.verdict.value}, {failed} failed checks>"


#: Each test's checks: ``item.stash[TEST_CHECKS]``.
TEST_CHECKS = pytest.StashKey[TestChecks]()


def checks_of(item: pytest.Item) -> TestChecks:
    """The :class:`TestChecks` of ``item``, created on first use."""
    return item.stash.setdefault(TEST_CHECKS, TestChecks())
