"""``hil tune``'s search: the smallest deadband whose pass rate is at least a target, with a
given confidence, spending cases where the answer is still uncertain.

Pure: the search never runs a case itself. Every case goes through one :data:`Evaluate`
function, ``evaluate(deadband_lbf, case_indices) -> [CaseOutcome]``, so how cases run (local
processes today, the study engine's sampled uncertainty on Dask later) is no concern of this
module's, and a test can hand it a known pass-probability curve.

How it searches
---------------
The deadbands form a grid, evenly spaced in log space (:func:`log_grid`). The search
**assumes the pass rate does not fall as the band widens** (a wider band gives the controller
more room before it acts, which is why the paper's moving-average filter holds ±5 lbf and not
±2.5); above a deadband shown to qualify every band is taken to qualify, below one shown to fail
every band is taken to fail. It then bisects the grid:

1. Pick the undecided grid point in the middle of the bracket (between the highest band shown
   not to qualify and the lowest shown to qualify).
2. Run cases there in batches, each batch at most doubling its sample and no larger than what
   could, if every case passed, lift its lower bound to the target, until its one-sided bound
   decides it: **qualifies** (lower bound >= target), **fails** (upper bound < target), or it
   reaches its case limit **undecided** (its rate is too close to the target to tell; the search
   then treats it as not shown to qualify and goes on above it).
3. Stop when the answer's neighbour below is decided, or when the budget is spent.

Case index ``i`` at every deadband is the same draw of the uncertainty (common random numbers):
deadbands are compared on the same noise and parameters, which sharpens the comparison and is
what makes outcomes monotone in the band when the controller is.

The bound at a deadband is re-judged after every batch (at most a handful of looks, the batch
sizes fixed in advance by the counts alone); the confidence is per deadband and is not
corrected for those looks or for the several deadbands. The search never measures a band above
one that qualified, so it cannot see the monotonicity assumption fail; ``hil sweep`` over the
bands around the answer can.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from hil.study.confidence import (
    CLOPPER_PEARSON,
    METHODS,
    cases_to_qualify,
    interval,
    lower_bound,
    upper_bound,
)

QUALIFIES, FAILS, UNDECIDED, UNTESTED = "qualifies", "fails", "undecided", "untested"
#: A case that did not finish with a verdict of its own (inconclusive, aborted) counts as not
#: passing, under this name in the failing-check counts.
NO_VERDICT = "(no pass or fail verdict)"
ASSUMPTION = ("the pass rate is assumed not to fall as the deadband widens: bands above one "
              "shown to qualify are taken to qualify, bands below one shown to fail are taken "
              "to fail")


@dataclass(frozen=True)
class CaseOutcome:
    """One case's outcome, as an :data:`Evaluate` returns it.

    Attributes:
        deadband_lbf: the band it ran at.
        index: the case index (the same draw of the uncertainty at every band).
        seed: the integer seed it ran with (``hil run --seed``).
        verdict: ``pass``, ``fail``, ``inconclusive``, ...; only ``pass`` passes.
        failed: names of the checks that failed.
        parameters: the sampled parameters, by name with their unit (empty: nominal).
        figures: key check values, by check name (for the report's ranking of cases).
        command: a command line that runs this case again.
    """

    deadband_lbf: float
    index: int
    seed: int
    verdict: str
    failed: tuple[str, ...] = ()
    parameters: Mapping[str, Any] = field(default_factory=dict)
    figures: Mapping[str, float] = field(default_factory=dict)
    command: str = ""

    @property
    def passed(self) -> bool:
        return self.verdict == "pass"

    def to_dict(self) -> dict[str, Any]:
        return {"deadband_lbf": self.deadband_lbf, "index": self.index, "seed": self.seed,
                "verdict": self.verdict, "failed": list(self.failed),
                "parameters": dict(self.parameters), "figures": dict(self.figures),
                "command": self.command}


#: How the search runs cases: ``evaluate(deadband_lbf, case_indices)`` returns one outcome per
#: index, in any order. The same (deadband, index) must always give the same outcome.
Evaluate = Callable[[float, Sequence[int]], list[CaseOutcome]]


@dataclass(frozen=True)
class Settings:
    """What the search aims for and may spend.

    Attributes:
        pass_rate: the target pass rate, in (0, 1).
        confidence: the one-sided confidence of the decision, in (0, 1).
        max_cases_per_deadband: the largest sample at one band (``hil tune --cases``).
        budget: the most cases in all.
        batch: the first batch at a band (later ones grow, see the module's docstring).
        method: ``clopper-pearson`` or ``wilson`` (:mod:`hil.study.confidence`).
    """

    pass_rate: float = 0.95
    confidence: float = 0.95
    max_cases_per_deadband: int = 200
    budget: int = 1000
    batch: int = 10
    method: str = CLOPPER_PEARSON

    def __post_init__(self) -> None:
        for name in ("pass_rate", "confidence"):
            value = getattr(self, name)
            if not 0.0 < value < 1.0:
                raise ValueError(f"{name}: expected a number strictly between 0 and 1, "
                                 f"got {value}")
        for name in ("max_cases_per_deadband", "budget", "batch"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name}: expected at least 1, got {getattr(self, name)}")
        if self.method not in METHODS:
            raise ValueError(f"method: expected one of {', '.join(METHODS)}, got {self.method!r}")


@dataclass
class Point:
    """What is known at one deadband of the grid."""

    deadband_lbf: float
    outcomes: list[CaseOutcome] = field(default_factory=list)

    @property
    def cases(self) -> int:
        return len(self.outcomes)

    @property
    def passed(self) -> int:
        return sum(o.passed for o in self.outcomes)

    def failing_checks(self) -> list[tuple[str, int]]:
        """Check names by the number of this band's cases they failed, most first."""
        counts: Counter[str] = Counter()
        for o in self.outcomes:
            if o.passed:
                continue
            counts.update(o.failed)
            if o.verdict != "fail":
                counts[NO_VERDICT] += 1
        return sorted(counts.items(), key=lambda item: (-item[1], item[0]))


def status(point: Point, settings: Settings) -> str:
    """``qualifies``, ``fails`` or ``undecided`` by the one-sided bounds; ``untested``."""
    if not point.cases:
        return UNTESTED
    if lower_bound(point.passed, point.cases, settings.confidence,
                   settings.method) >= settings.pass_rate:
        return QUALIFIES
    if upper_bound(point.passed, point.cases, settings.confidence,
                   settings.method) < settings.pass_rate:
        return FAILS
    return UNDECIDED


@dataclass
class TuneResult:
    """The search's answer and everything behind it."""

    answer_lbf: float | None
    #: Whether the answer is settled: the band below it failed (or the answer is the range's
    #: lowest band), or, with no answer, the range's widest band failed.
    decided: bool
    reason: str
    settings: Settings
    grid: list[float]
    points: list[Point]
    cases_used: int
    assumption: str = ASSUMPTION
    #: Stopped by Ctrl-C: what finished is kept, the answer (if any) still holds its bound.
    interrupted: bool = False

    def measured(self) -> list[Point]:
        return [p for p in self.points if p.cases]

    def status(self, point: Point) -> str:
        return status(point, self.settings)

    def below_answer(self) -> list[Point]:
        """The measured bands narrower than the answer (all of them when there is none)."""
        return [p for p in self.measured()
                if self.answer_lbf is None or p.deadband_lbf < self.answer_lbf]

    def curve(self) -> list[dict[str, Any]]:
        """One row per measured band: rate, two-sided interval, one-sided bounds, status and
        the checks that fail most."""
        s = self.settings
        rows = []
        for p in self.measured():
            low, high = interval(p.passed, p.cases, s.confidence, s.method)
            rows.append({
                "deadband_lbf": p.deadband_lbf, "cases": p.cases, "passed": p.passed,
                "pass_rate": p.passed / p.cases, "interval": [low, high],
                "lower_bound": lower_bound(p.passed, p.cases, s.confidence, s.method),
                "upper_bound": upper_bound(p.passed, p.cases, s.confidence, s.method),
                "status": self.status(p),
                "failing_checks": [{"check": name, "cases": n}
                                   for name, n in p.failing_checks()],
            })
        return rows

    def to_dict(self) -> dict[str, Any]:
        """Plain data for ``--json``: the answer under ``smallest_stable_deadband_lbf``."""
        s = self.settings
        return {
            "smallest_stable_deadband_lbf": self.answer_lbf,
            "decided": self.decided,
            "reason": self.reason,
            "target_pass_rate": s.pass_rate,
            "confidence": s.confidence,
            "method": s.method,
            "max_cases_per_deadband": s.max_cases_per_deadband,
            "budget": s.budget,
            "cases_used": self.cases_used,
            "interrupted": self.interrupted,
            "assumption": self.assumption,
            "grid_lbf": list(self.grid),
            "curve": self.curve(),
            "cases": [o.to_dict() for p in self.measured() for o in p.outcomes],
        }


def log_grid(low_lbf: float, high_lbf: float, per_octave: int = 4,
             resolution_lbf: float = 0.01) -> list[float]:
    """Deadbands from ``low_lbf`` to ``high_lbf`` (both included), ``per_octave`` steps per
    doubling, evenly in log space, rounded to ``resolution_lbf`` (the DBC's Deadband_lbf
    resolution) without duplicates."""
    if not (0 < low_lbf <= high_lbf and math.isfinite(high_lbf)):
        raise ValueError(f"expected 0 < low <= high, got {low_lbf:g}..{high_lbf:g}")
    if per_octave < 1:
        raise ValueError(f"expected at least one step per octave, got {per_octave}")
    steps = max(1, math.ceil(round(per_octave * math.log2(high_lbf / low_lbf), 9)))
    raw = [low_lbf * (high_lbf / low_lbf) ** (j / steps) for j in range(steps + 1)]
    digits = max(0, -math.floor(math.log10(resolution_lbf)))
    grid = sorted({max(resolution_lbf, round(round(v / resolution_lbf) * resolution_lbf,
                                             digits)) for v in raw})
    return grid


def _next_batch(point: Point, settings: Settings, remaining: int) -> int:
    """Cases to add at a band: enough to qualify if all pass, at most doubling the sample."""
    s = settings
    room = min(remaining, s.max_cases_per_deadband - point.cases)
    need = cases_to_qualify(point.passed, point.cases, s.pass_rate, s.confidence, s.method,
                            limit=s.max_cases_per_deadband)
    grow = max(s.batch, point.cases)  # double the sample at most, never below one batch
    wanted = grow if need is None else max(1, min(need, grow))
    return max(0, min(room, wanted))


def search(
    evaluate: Evaluate,
    grid: Sequence[float],
    settings: Settings | None = None,
    *,
    on_batch: Callable[[Point, str, int], None] | None = None,
) -> TuneResult:
    """Find the smallest grid deadband whose pass rate is at least ``settings.pass_rate``
    with ``settings.confidence``; see the module's docstring for how.

    Args:
        evaluate: runs cases (:data:`Evaluate`).
        grid: the candidate deadbands, any order (sorted here).
        on_batch: told after each batch: the band, its status now and the cases used so far.

    Raises:
        ValueError: an empty grid, or an ``evaluate`` that returns the wrong cases.
    """
    settings = settings or Settings()
    bands = sorted({float(d) for d in grid})
    if not bands:
        raise ValueError("expected at least one deadband to search")
    points = [Point(d) for d in bands]
    capped: set[int] = set()
    try:
        while True:
            low, high = _bracket(points, settings, capped)
            used = sum(p.cases for p in points)
            if high == low + 1 or used >= settings.budget:
                return _result(points, settings, capped)
            open_ = [i for i in range(low + 1, high)
                     if status(points[i], settings) == UNDECIDED and i not in capped]
            i = open_[0] if open_ else (low + high) // 2
            count = _next_batch(points[i], settings, settings.budget - used)
            if count == 0:  # this band is at its limit, undecided: go on above it
                capped.add(i)
                continue
            start = points[i].cases
            indices = list(range(start, start + count))
            outcomes = evaluate(points[i].deadband_lbf, indices)
            got = sorted(o.index for o in outcomes)
            if got != indices or any(o.deadband_lbf != points[i].deadband_lbf
                                     for o in outcomes):
                raise ValueError(
                    f"evaluate({points[i].deadband_lbf:g}, {start}..{start + count - 1}) "
                    f"returned cases {got[:5]}...; expected one per index asked")
            points[i].outcomes = points[i].outcomes + sorted(outcomes, key=lambda o: o.index)
            if on_batch is not None:
                on_batch(points[i], status(points[i], settings), used + count)
    except KeyboardInterrupt:
        # Keep what finished (a batch is added whole or not at all); the running one is lost.
        return _result(points, settings, capped, interrupted=True)


def _bracket(points: list[Point], settings: Settings, capped: set[int]) -> tuple[int, int]:
    """(highest band below the lowest qualifying one that failed or is undecided at its
    limit, or -1; lowest qualifying band, or len(points))."""
    states = [status(p, settings) for p in points]
    high = next((i for i, st in enumerate(states) if st == QUALIFIES), len(points))
    low = max((i for i in range(high) if states[i] == FAILS or i in capped), default=-1)
    return low, high


def _result(points: list[Point], settings: Settings, capped: set[int], *,
            interrupted: bool = False) -> TuneResult:
    low, high = _bracket(points, settings, capped)
    used = sum(p.cases for p in points)
    grid = [p.deadband_lbf for p in points]
    answer = grid[high] if high < len(points) else None
    states = [status(p, settings) for p in points]
    settled = high == low + 1
    if settled and high == 0:
        decided, reason = True, (f"the range's narrowest band ±{grid[0]:g} lbf qualifies; a "
                                 "narrower one may too (widen --deadbands downwards)")
    elif settled and answer is None:
        decided = states[low] == FAILS
        reason = (f"no band up to ±{grid[-1]:g} lbf qualifies: ±{grid[low]:g} lbf "
                  + ("fails" if decided else "is undecided at its case limit"))
    elif settled:
        decided = states[low] == FAILS
        below = points[low]
        reason = (f"±{answer:g} lbf qualifies and ±{below.deadband_lbf:g} lbf "
                  + ("fails" if decided else
                     f"is undecided after {below.cases} cases "
                     f"({below.passed}/{below.cases} passed): a band between may qualify "
                     "with more cases (--cases)"))
    elif interrupted:
        decided = False
        reason = (f"interrupted after {used} cases"
                  + (f"; ±{answer:g} lbf qualifies, narrower bands are not decided"
                     if answer is not None else "; no band was shown to qualify yet"))
    else:
        decided = False
        reason = (f"the budget of {settings.budget} cases is spent"
                  + (f"; ±{answer:g} lbf qualifies, narrower bands are not decided"
                     if answer is not None else "; no band was shown to qualify"))
    return TuneResult(answer, decided, reason, settings, grid, points, used,
                      interrupted=interrupted)
