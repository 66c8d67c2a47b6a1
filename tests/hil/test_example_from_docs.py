"""The example of docs/writing-hil-tests.md, as it is there: proof that it runs."""


def test_kalman_holds_the_tightest_band(hil_run):
    result = hil_run("paper-step", controller="kf", deadband_lbf=1.25)

    # The run's verdict: every check within its limit.
    assert result.passed, result.summary()

    # A limit of this test's own: the valves may open at most 5 times in any minute.
    assert result.check("valves.max_opens_per_min", at_most=5)

    # The record is there for anything the checks do not cover: the run ends on the low step.
    assert abs(result.record.force_true_lbf[-1] - 15.0) <= 1.25
