"""A sweep row with no failed case whose cases did not all pass is undetermined: never "fails",
never agreeing with the paper (a row of errors at MA ±2.5 used to read "fails 3/3 ✓", exit 0).
A row with a failed case fails, whatever its other cases."""

from __future__ import annotations

import pytest

from hil.runner.sweep import summarise
from hil.study.engine import CaseResult, StudyCase


def _results(verdicts, controller="ma", deadband=2.5):
    return [CaseResult(StudyCase("paper-step", controller, deadband, seed, draw=seed), v,
                       error="cylinder below ambient" if v == "error" else None)
            for seed, v in enumerate(verdicts)]


@pytest.mark.parametrize("verdicts", [("error",) * 3, ("inconclusive",) * 3,
                                      ("pass", "pass", "error")])
def test_a_row_with_unjudged_cases_is_undetermined(verdicts):
    (row,) = summarise(_results(verdicts), ["ma"], [2.5])["rows"]
    assert row["paper_holds"] is False  # the paper: MA fails ±2.5
    assert row["holds"] is None and row["agrees_with_paper"] is None
    assert row["errors"] + row["inconclusive"] == sum(v != "pass" for v in verdicts)


def test_a_failed_case_fails_the_row_beside_unjudged_ones():
    # A failure is evidence no unjudged case takes back: the row fails (and so agrees with the
    # paper's "MA fails ±2.5"), with the unjudged case counted, not hidden as undetermined.
    (row,) = summarise(_results(("fail", "fail", "error")), ["ma"], [2.5])["rows"]
    assert row["holds"] is False and row["agrees_with_paper"] is True
    assert row["failed"] == 2 and row["errors"] + row["inconclusive"] == 1


def test_judged_rows_still_hold_or_fail():
    (fails,) = summarise(_results(("fail",) * 3), ["ma"], [2.5])["rows"]
    assert fails["holds"] is False and fails["agrees_with_paper"] is True
    (holds,) = summarise(_results(("pass",) * 3, "kf", 1.25), ["kf"], [1.25])["rows"]
    assert holds["holds"] is True and holds["agrees_with_paper"] is True


def test_a_cut_short_sweep_is_not_compared_with_the_paper():
    # 30 s of paper-step is not the paper's run: MA ±2.5 failing there (on the gas check of a
    # cut run) agreed with the paper's "fails" and exited 0.
    from hil.runner.sweep import run_sweep

    (row,) = run_sweep(["ma"], [2.5], 1, duration_s=30.0, workers=1)["rows"]
    assert row["paper_holds"] is None and row["agrees_with_paper"] is None
