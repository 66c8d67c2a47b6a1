"""A run too short to judge the controller's stability is inconclusive, never a pass
(``record.longest_hold_s``), live, from its run folder and from its bus log alike."""

from __future__ import annotations

import pytest

from hil.checks import (
    LONGEST_HOLD_CHECK,
    SPECS,
    Measurement,
    Outcome,
    Verdict,
    at_least,
    evaluate,
    verdict,
)
from hil.recorded import load
from hil.runner.run import RunOptions, run_bench
from tests.checks.test_checks import record


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    """paper-step cut to 0.1 s: one sample, in band, every stability check passes on it."""
    out = tmp_path_factory.mktemp("short")
    return run_bench(RunOptions(scenario="paper-step", duration_s=0.1, out_dir=out)), out


def test_a_tenth_of_a_second_is_inconclusive_with_how_much_it_had_and_needs(short_run):
    result, _ = short_run
    assert result.verdict is Verdict.INCONCLUSIVE
    hold = result.check(LONGEST_HOLD_CHECK)
    assert hold.value == pytest.approx(0.1) and hold.limit == at_least(15.0)
    assert "too short to judge" in hold.detail
    assert "0.1 s" in hold.detail and "15 s" in hold.detail
    # What made it read as a pass on main: the stability checks pass on one sample.
    assert result.check("stability.max_settling_time_s").passed
    assert result.report["verdict"] == "inconclusive"


@pytest.mark.parametrize("what", ["folder", "bus log"])
def test_hil_check_of_its_files_says_the_same(short_run, what):
    _, out = short_run
    recorded = load(out if what == "folder" else out / "bus.blf")
    measurements, outcome = recorded.judge()
    assert outcome is Verdict.INCONCLUSIVE
    hold = {m.name: m for m in measurements}[LONGEST_HOLD_CHECK]
    assert hold.judged and not hold.passed and "too short to judge" in hold.detail


def test_the_command_line_exits_inconclusive(tmp_path, capsys):
    from hil.cli import main

    code = main(["run", "--no-dashboard", "--scenario", "paper-step", "--duration", "0.1",
                 "--html", "off", "--out", str(tmp_path / "r")])
    out = " ".join(capsys.readouterr().out.split())
    assert code == 2, out
    assert "verdict: inconclusive" in out and "too short to judge" in out


def test_a_run_long_enough_passes_and_a_lowered_limit_is_honoured():
    # 16 s of the paper's first hold: long enough by default.
    assert run_bench(RunOptions(duration_s=16.0)).verdict is Verdict.PASS
    # Lowered on purpose, the short run is judged on what it has.
    lowered = run_bench(RunOptions(duration_s=1.0, limits={LONGEST_HOLD_CHECK: 1.0}))
    assert lowered.verdict is Verdict.PASS
    assert lowered.check(LONGEST_HOLD_CHECK).limit == at_least(1.0)


def test_the_limit_is_its_own_not_the_settling_limit():
    rec = record([30.0] * 100)  # one 10 s hold, in band throughout
    by = {m.name: m for m in evaluate(rec)}
    assert not by[LONGEST_HOLD_CHECK].passed  # 10 s < 15 s
    assert verdict(list(by.values())) is Verdict.INCONCLUSIVE
    # A scenario that loosens settling still needs a hold of 15 s to be judged at all.
    by = {m.name: m for m in evaluate(rec, {"stability.max_settling_time_s": 999.0})}
    assert by[LONGEST_HOLD_CHECK].limit == at_least(15.0) and not by[LONGEST_HOLD_CHECK].passed
    by = {m.name: m for m in evaluate(rec, {LONGEST_HOLD_CHECK: 8.0})}
    assert by[LONGEST_HOLD_CHECK].limit == at_least(8.0) and by[LONGEST_HOLD_CHECK].passed
    assert verdict(list(by.values())) is Verdict.PASS


def test_the_longest_hold_counts_not_the_whole_run():
    # 20 s of run, but a setpoint step every 5 s: no hold in which settling could fail.
    force = [30.0] * 200
    setpoint = [30.0 if (k // 50) % 2 == 0 else 31.0 for k in range(200)]
    hold = {m.name: m for m in evaluate(record(force, setpoint=setpoint))}[LONGEST_HOLD_CHECK]
    assert hold.value == pytest.approx(5.0) and not hold.passed
    assert hold.extra["holds"] == 4


def test_an_empty_record_is_too_short():
    from hil.checks import evidence, resolve_limits

    (hold,) = evidence.measure(record([]), resolve_limits())
    assert hold.value == 0 and not hold.passed and "no sample" in hold.detail


def _m(name, ok):
    spec = SPECS[name]
    return Measurement(name, 0.0, spec.unit, spec.default, Outcome.PASS if ok else Outcome.FAIL)


def test_too_short_stops_a_pass_not_a_failure():
    short = _m(LONGEST_HOLD_CHECK, False)
    assert verdict([short, _m("valves.interlock_violations", True)]) is Verdict.INCONCLUSIVE
    # What a short run saw fail, failed.
    assert verdict([short, _m("valves.interlock_violations", False)]) is Verdict.FAIL
    # The record's length judges no controller: alone it passes nothing.
    assert verdict([_m(LONGEST_HOLD_CHECK, True)]) is Verdict.INCONCLUSIVE
    # The other "cannot judge" cases stay as they were.
    assert verdict([short, _m("timing.bench_schedule_error_p99_us", False),
                    _m("valves.interlock_violations", False)]) is Verdict.INCONCLUSIVE
