"""``hil tune``'s search on the real bench (firmware stub on an in-process virtual bus, the
paper's plant and scenario), in small: the paper's deadband finding, and cases that depend on
nothing but their index."""

from __future__ import annotations

import pytest

from hil.errors import ConfigError
from hil.study.definition import load_study
from hil.study.seeds import draw, draws
from hil.study.tune import Settings, search
from hil.study.tune_cases import StudyCases as LocalCases
from hil.study.uncertainty import Uncertainty

# Small enough for a test (four cases decide a band at 70 %/70 %), big enough to mean something.
SMALL = Settings(pass_rate=0.7, confidence=0.7, max_cases_per_deadband=8, budget=40, batch=4)


@pytest.mark.slow
def test_tune_on_the_bench_finds_the_papers_bands():
    # The paper (section IV.B): the moving average holds ±5 lbf but not ±2.5; the Kalman filter
    # holds ±1.25.
    with LocalCases("ma", workers=2) as ma:
        result = search(ma, [2.5, 5.0], SMALL)
    assert result.answer_lbf == 5.0
    assert result.decided
    below = {p.deadband_lbf: p for p in result.points}[2.5]
    assert below.passed == 0
    assert "stability.limit_cycle_segments" in dict(below.failing_checks())
    with LocalCases("kf", workers=2) as kf:
        result = search(kf, [1.25, 2.5], SMALL)
    assert result.answer_lbf == 1.25
    assert result.cases_used >= 4


def test_a_case_is_its_index_whatever_the_workers():
    indices = [3, 0, 5, 1]
    with LocalCases("kf", workers=1, duration_s=60) as one:
        serial = one(0.5, indices)
    with LocalCases("kf", workers=2, duration_s=60) as two:
        parallel = two(0.5, indices)
    assert serial == parallel
    assert [o.index for o in serial] == indices
    # Case i is the study engine's draw i, the same as hil sweep's case i.
    assert [o.seed for o in serial] == [d.seed for d in draws(Uncertainty(), 0, indices)]
    assert draw(Uncertainty(), 1, 0).seed != draw(Uncertainty(), 0, 0).seed


def test_tune_cases_are_drawn_from_a_studys_uncertainty_like_the_sweeps():
    study = load_study("fixtures/studies/valves-and-noise.toml")
    indices = [2, 0]
    with LocalCases("kf", workers=1, duration_s=30, root_seed=7,
                    uncertainty=study.uncertainty) as runner:
        outcomes = runner(2.5, indices)
    expected = draws(study.uncertainty, 7, indices)
    assert [o.parameters for o in outcomes] == [d.parameters for d in expected]
    assert [o.seed for o in outcomes] == [d.seed for d in expected]
    assert set(outcomes[0].parameters) == set(study.uncertainty.names)
    # Its printed command repeats the case with those parameters.
    assert all(f"--param {name}=" in outcomes[0].command for name in study.uncertainty.names)


def test_what_no_case_could_run_is_refused_before_any_runs():
    with pytest.raises(ConfigError, match="--controller"):
        LocalCases("external").check([1.0])
    with pytest.raises(ConfigError, match="no-such"):
        LocalCases("kf", scenario="no-such").check([1.0])
    LocalCases("kf").check([0.5, 8.0])  # the default range fits the DBC
