"""The tune search against synthetic benches with known pass-probability curves.

Derandomized: case ``i`` passes at band ``d`` exactly when ``u_i < p(d)``, with ``u_i`` the
golden-ratio sequence. The same ``u_i`` at every band (as the real bench's case ``i`` is the same
draw of the uncertainty), so a monotone ``p`` gives monotone outcomes, and the first ``n``
cases' pass rate is within a few ``1/n`` of ``p``.
"""

from __future__ import annotations

import itertools
import math

import pytest

from hil.study.confidence import lower_bound
from hil.study.tune import (
    FAILS,
    NO_VERDICT,
    QUALIFIES,
    UNDECIDED,
    CaseOutcome,
    Settings,
    log_grid,
    search,
)

GOLDEN = (math.sqrt(5) - 1) / 2


def u(i: int) -> float:
    return (0.5 + i * GOLDEN) % 1.0


class Synthetic:
    """An Evaluate over a known curve ``p(deadband)``; remembers every call."""

    def __init__(self, p, failing_check: str = "stability.limit_cycle_segments"):
        self.p = p
        self.calls: list[tuple[float, list[int]]] = []
        self.failing_check = failing_check

    def __call__(self, deadband_lbf, indices):
        self.calls.append((deadband_lbf, list(indices)))
        out = []
        for i in reversed(indices):  # any order is allowed; the search sorts
            ok = u(i) < self.p(deadband_lbf)
            out.append(CaseOutcome(deadband_lbf, i, 1000 + i, "pass" if ok else "fail",
                                   () if ok else (self.failing_check,)))
        return out

    @property
    def cases(self) -> int:
        return sum(len(ix) for _, ix in self.calls)


GRID = log_grid(0.5, 8.0, per_octave=4)


def step_at(edge_lbf):
    return lambda d: 1.0 if d >= edge_lbf else 0.0


def test_log_grid_is_even_in_log_space_and_keeps_both_ends():
    assert GRID[0] == 0.5 and GRID[-1] == 8.0
    assert len(GRID) == 17  # four octaves, four steps each
    assert GRID[4] == 1.0 and GRID[8] == 2.0 and GRID[12] == 4.0
    ratios = [b / a for a, b in itertools.pairwise(GRID)]
    assert all(abs(r - 2 ** 0.25) < 0.02 for r in ratios)
    assert log_grid(1.25, 1.25) == [1.25]
    assert log_grid(0.01, 0.02, per_octave=8) == [0.01, 0.02]  # 0.01 lbf resolution, no repeats
    with pytest.raises(ValueError):
        log_grid(2.0, 1.0)


def test_a_step_curve_finds_the_edge_and_proves_the_band_below_fails():
    bench = Synthetic(step_at(1.19))
    result = search(bench, GRID, Settings(pass_rate=0.95, confidence=0.95))
    assert result.answer_lbf == 1.19
    assert result.decided
    statuses = {row["deadband_lbf"]: row["status"] for row in result.curve()}
    assert statuses[1.19] == QUALIFIES and statuses[1.0] == FAILS
    answer = next(p for p in result.points if p.deadband_lbf == 1.19)
    # The rule of 59: with no failures, 59 cases and not one more qualify at 95 %/95 %.
    assert answer.cases == 59
    # A band that fails every case is decided by its first batch.
    below = next(p for p in result.points if p.deadband_lbf == 1.0)
    assert below.cases == 10
    # Bisection: far fewer bands measured than the grid has.
    assert len(result.measured()) <= 6
    assert result.cases_used == bench.cases <= 6 * 59


def test_cases_are_the_same_draws_at_every_band_and_asked_in_order():
    bench = Synthetic(step_at(3.0))
    search(bench, GRID)
    seen: dict[float, list[int]] = {}
    for band, indices in bench.calls:
        seen.setdefault(band, []).extend(indices)
    for indices in seen.values():
        assert indices == list(range(len(indices)))  # 0, 1, 2, ... at each band, no gaps


def test_the_search_is_deterministic():
    curve = lambda d: 1 / (1 + math.exp(-6 * (math.log(d) - math.log(2.2))))  # noqa: E731
    one = search(Synthetic(curve), GRID).to_dict()
    two = search(Synthetic(curve), GRID).to_dict()
    assert one == two


def test_a_smooth_curve_gives_a_band_whose_true_rate_meets_the_target():
    # p crosses 0.95 at d ≈ 2.2 * e**(ln(19)/6) ≈ 3.59 lbf.
    curve = lambda d: 1 / (1 + math.exp(-6 * (math.log(d) - math.log(2.2))))  # noqa: E731
    settings = Settings(pass_rate=0.95, confidence=0.95, max_cases_per_deadband=400,
                        budget=3000)
    result = search(Synthetic(curve), GRID, settings)
    assert result.answer_lbf is not None
    assert curve(result.answer_lbf) >= 0.95  # no false pass
    # ... and the answer is at most two grid steps above the true crossing.
    assert GRID.index(result.answer_lbf) <= min(i for i, d in enumerate(GRID)
                                                if curve(d) >= 0.95) + 2
    for row in result.curve():
        low, high = row["interval"]
        assert low <= row["pass_rate"] <= high
        assert low <= curve(row["deadband_lbf"]) <= high  # the curve's truth inside its band


def test_no_band_qualifying_answers_none_and_says_so():
    bench = Synthetic(lambda d: 0.0)
    result = search(bench, GRID)
    assert result.answer_lbf is None
    assert result.decided
    assert "no band up to ±8 lbf qualifies" in result.reason
    assert result.to_dict()["smallest_stable_deadband_lbf"] is None
    # Every band failing every case: each probe is one batch, a bisection's worth of them.
    assert result.cases_used == 10 * len(result.measured()) <= 10 * 6


def test_every_band_qualifying_answers_the_lowest_and_says_a_narrower_might():
    result = search(Synthetic(lambda d: 1.0), GRID)
    assert result.answer_lbf == 0.5
    assert "narrowest band" in result.reason


def test_a_band_on_the_target_stays_undecided_at_its_limit_and_the_search_goes_above_it():
    # Exactly 0.95 at 1.68 lbf: no sample size decides it; everything wider always passes.
    curve = lambda d: 1.0 if d >= 2.0 else (0.95 if d >= 1.68 else 0.0)  # noqa: E731
    settings = Settings(max_cases_per_deadband=120, budget=2000)
    result = search(Synthetic(curve), GRID, settings)
    assert result.answer_lbf == 2.0
    assert not result.decided
    assert "±1.68 lbf is undecided after 120 cases" in result.reason
    row = next(r for r in result.curve() if r["deadband_lbf"] == 1.68)
    assert row["status"] == UNDECIDED and row["cases"] == 120


def test_the_budget_is_never_exceeded_and_a_short_one_is_reported():
    settings = Settings(budget=70)
    bench = Synthetic(step_at(1.19))
    result = search(bench, GRID, settings)
    assert bench.cases == result.cases_used <= 70
    assert not result.decided
    assert "budget of 70 cases is spent" in result.reason


def test_the_answer_is_never_a_band_whose_own_bound_misses_the_target():
    for edge in GRID[1:]:
        result = search(Synthetic(step_at(edge)), GRID, Settings(pass_rate=0.9,
                                                                 confidence=0.99))
        answer = next(p for p in result.points if p.deadband_lbf == result.answer_lbf)
        assert lower_bound(answer.passed, answer.cases, 0.99) >= 0.9
        assert result.answer_lbf == edge


def test_failing_checks_are_counted_per_band_most_first():
    def bench(deadband_lbf, indices):
        out = []
        for i in indices:
            if deadband_lbf >= 4.0:
                out.append(CaseOutcome(deadband_lbf, i, i, "pass"))
            elif i % 3 == 0:
                out.append(CaseOutcome(deadband_lbf, i, i, "inconclusive", ()))
            else:
                out.append(CaseOutcome(deadband_lbf, i, i, "fail",
                                       ("stability.limit_cycle_segments",)
                                       + (("valves.max_opens_per_min",) if i % 2 else ())))
        return out

    result = search(bench, GRID)
    assert result.answer_lbf == 4.0
    below = result.below_answer()
    assert below and all(p.deadband_lbf < 4.0 for p in below)
    checks = below[0].failing_checks()
    # indices 0..9: 0,3,6,9 no verdict; 1,2,4,5,7,8 limit cycling; 1,5,7 also opens.
    assert checks == [("stability.limit_cycle_segments", 6), (NO_VERDICT, 4),
                      ("valves.max_opens_per_min", 3)]


def test_an_evaluate_that_drops_cases_is_an_error():
    def bad(deadband_lbf, indices):
        return [CaseOutcome(deadband_lbf, i, i, "pass") for i in indices[:-1]]

    with pytest.raises(ValueError, match="expected one per index"):
        search(bad, GRID)


@pytest.mark.parametrize(("field", "value"), [("pass_rate", 1.0), ("confidence", 0.0),
                                              ("budget", 0), ("batch", 0),
                                              ("method", "agresti")])
def test_bad_settings_are_refused(field, value):
    with pytest.raises(ValueError, match=field):
        Settings(**{field: value})


def test_ctrl_c_keeps_every_finished_batch_wherever_it_lands():
    bench = Synthetic(step_at(1.19))
    calls = []

    def interrupted_on_third_call(deadband_lbf, indices):
        calls.append(deadband_lbf)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return bench(deadband_lbf, indices)

    result = search(interrupted_on_third_call, GRID)
    assert result.interrupted and not result.decided
    assert result.cases_used == bench.cases == sum(p.cases for p in result.points)
    assert "interrupted after" in result.reason

    # Between batches (here in the progress callback): the batch that just finished is kept.
    def stop_after_second(point, state, used):
        if used >= 20:
            raise KeyboardInterrupt

    result = search(Synthetic(step_at(1.19)), GRID, on_batch=stop_after_second)
    assert result.interrupted
    assert result.cases_used == 20
    assert result.to_dict()["interrupted"] is True
