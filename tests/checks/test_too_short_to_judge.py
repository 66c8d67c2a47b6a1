"""A run with no hold that could fail settling is inconclusive, never a pass
(``record.longest_judged_hold_s``), live, from its run folder and from its bus log alike: too
short a run, a run in which the controller had nothing to do, a hold cut off before its settling
could fail."""

from __future__ import annotations

import pytest

from hil.checks import (
    JUDGED_HOLD_CHECK,
    SPECS,
    Measurement,
    Outcome,
    Verdict,
    at_least,
    evaluate,
    verdict,
)
from hil.errors import ConfigError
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
    hold = result.check(JUDGED_HOLD_CHECK)
    assert hold.value == 0 and hold.limit == at_least(15.0)
    assert "too short to judge" in hold.detail and "never left the band" in hold.detail
    assert "15 s" in hold.detail
    # What made it read as a pass on main: the stability checks pass on one sample.
    assert result.check("stability.max_settling_time_s").passed
    assert result.report["verdict"] == "inconclusive"


@pytest.mark.parametrize("what", ["folder", "bus log"])
def test_hil_check_of_its_files_says_the_same(short_run, what):
    _, out = short_run
    recorded = load(out if what == "folder" else out / "bus.blf")
    measurements, outcome = recorded.judge()
    assert outcome is Verdict.INCONCLUSIVE
    hold = {m.name: m for m in measurements}[JUDGED_HOLD_CHECK]
    assert hold.judged and not hold.passed and "too short to judge" in hold.detail


def test_the_command_line_exits_inconclusive(tmp_path, capsys):
    from hil.cli import main

    code = main(["run", "--no-dashboard", "--scenario", "paper-step", "--duration", "0.1",
                 "--html", "off", "--out", str(tmp_path / "r")])
    out = " ".join(capsys.readouterr().out.split())
    assert code == 2, out
    assert "verdict: inconclusive" in out and "too short to judge" in out


@pytest.fixture(scope="module")
def idle_run(tmp_path_factory):
    """paper-step's first 16 s: the plant starts at the first setpoint (44.995 lbf in 45 ± 5),
    no valve opens, the controller has nothing to do. On main at 87f5a55 it read pass."""
    out = tmp_path_factory.mktemp("idle")
    return run_bench(RunOptions(scenario="paper-step", duration_s=16.0, out_dir=out)), out


def test_a_hold_the_controller_had_nothing_to_do_in_judges_nothing(idle_run):
    result, _ = idle_run
    assert result.verdict is Verdict.INCONCLUSIVE
    hold = result.check(JUDGED_HOLD_CHECK)
    assert hold.value == 0 and not hold.passed
    assert "never left the band" in hold.detail and "nothing to regulate" in hold.detail
    assert hold.extra["holds"] == 1 and hold.extra["judged_holds"] == 0


@pytest.mark.parametrize("what", ["folder", "bus log"])
def test_an_idle_run_checked_from_its_files_is_inconclusive_too(idle_run, what):
    _, out = idle_run
    measurements, outcome = load(out if what == "folder" else out / "bus.blf").judge()
    assert outcome is Verdict.INCONCLUSIVE
    hold = {m.name: m for m in measurements}[JUDGED_HOLD_CHECK]
    assert hold.judged and not hold.passed and hold.value < 15.0
    # The bus carries no true force: the measured force is judged instead, and its noise
    # (sigma 2.19 lbf in a 5 lbf band) takes it out of the band now and then.
    assert ("measured force" if what == "bus log" else "true force") in hold.detail


def test_a_run_past_the_first_step_passes_and_a_lowered_limit_is_honoured():
    # The step at 52.5 s takes the force out of the band; 70 s leaves 17.4 s after it.
    long_enough = run_bench(RunOptions(duration_s=70.0))
    assert long_enough.verdict is Verdict.PASS
    assert long_enough.check(JUDGED_HOLD_CHECK).value >= 15.0
    # Lowered on purpose, the run is judged on the 7.4 s it has after the step, and says so.
    lowered = run_bench(RunOptions(duration_s=60.0, limits={JUDGED_HOLD_CHECK: 5.0}))
    assert lowered.verdict is Verdict.PASS
    hold = lowered.check(JUDGED_HOLD_CHECK)
    assert hold.limit == at_least(5.0) and "lowered from 15 s" in hold.detail
    # Not lowered, the detail says nothing of the kind.
    assert "lowered" not in long_enough.check(JUDGED_HOLD_CHECK).detail


@pytest.mark.parametrize("bound", [0.0, -1.0])
def test_a_bound_of_nothing_is_refused_naming_the_field(bound):
    with pytest.raises(ConfigError) as error:
        evaluate(record([30.0] * 10), {JUDGED_HOLD_CHECK: bound})
    assert error.value.field == f"limits.{JUDGED_HOLD_CHECK}"


def test_the_command_line_refuses_a_zero_bound(tmp_path, capsys):
    from hil.cli import main

    code = main(["run", "--no-dashboard", "--duration", "1", "--html", "off", "--limit",
                 f"{JUDGED_HOLD_CHECK}=0", "--out", str(tmp_path / "r")])
    out = capsys.readouterr()
    assert code == 3 and JUDGED_HOLD_CHECK in out.out + out.err


def _approach(out_s, hold_s, *, settles, setpoint=30.0):
    """One hold of ``hold_s`` at 10 Hz: the force 5 lbf out of the 30 ± 2 band for ``out_s``,
    then in it (``settles``) or still out at the end."""
    n, k = round(hold_s / 0.1), round(out_s / 0.1)
    force = [setpoint + 5.0] * k + [setpoint] * (n - k)
    if not settles:
        force[-1] = setpoint + 5.0
    return force


def test_the_limit_is_its_own_and_follows_a_tighter_settling_limit_down():
    rec = record(_approach(2.0, 10.0, settles=True))  # out at its start, settled at 2 s, 10 s
    by = {m.name: m for m in evaluate(rec)}
    assert by[JUDGED_HOLD_CHECK].value == pytest.approx(9.9) and not by[JUDGED_HOLD_CHECK].passed
    assert verdict(list(by.values())) is Verdict.INCONCLUSIVE
    # A scenario that loosens settling still needs 15 s after the force left the band.
    by = {m.name: m for m in evaluate(rec, {"stability.max_settling_time_s": 999.0})}
    assert by[JUDGED_HOLD_CHECK].limit == at_least(15.0) and not by[JUDGED_HOLD_CHECK].passed
    # One that tightens it to 6 s is judged by 6 s: a 10 s hold could fail that (on main at
    # 87f5a55 it stayed at 15 s: inconclusive).
    by = {m.name: m for m in evaluate(rec, {"stability.max_settling_time_s": 6.0})}
    assert by[JUDGED_HOLD_CHECK].limit == at_least(6.0) and by[JUDGED_HOLD_CHECK].passed
    assert "tighter than 15 s" in by[JUDGED_HOLD_CHECK].detail
    assert verdict(list(by.values())) is Verdict.PASS
    by = {m.name: m for m in evaluate(rec, {JUDGED_HOLD_CHECK: 8.0})}
    assert by[JUDGED_HOLD_CHECK].limit == at_least(8.0) and by[JUDGED_HOLD_CHECK].passed
    assert verdict(list(by.values())) is Verdict.PASS


def test_a_hold_in_band_throughout_judges_nothing_however_long():
    by = {m.name: m for m in evaluate(record([30.5] * 600))}  # 60 s in band
    assert by[JUDGED_HOLD_CHECK].value == 0 and not by[JUDGED_HOLD_CHECK].passed
    assert verdict(list(by.values())) is Verdict.INCONCLUSIVE


def test_a_force_pushed_out_mid_hold_starts_the_judged_span_there():
    # 60 s in band, pushed out at 30 s (a payload, a fault), back in at 32 s.
    force = [30.0] * 600
    force[300:320] = [35.0] * 20
    hold = {m.name: m for m in evaluate(record(force))}[JUDGED_HOLD_CHECK]
    assert hold.value == pytest.approx(29.9) and hold.passed and hold.at_s == pytest.approx(30.0)


def test_a_hold_exactly_the_settling_limit_that_never_settled_is_not_a_pass():
    # 150 samples at 10 Hz, out of band at the start and again at the end: never settled, a
    # settling time of 15.0 s, which passed "<= 15" (and the hold ">= 15") on main at 87f5a55.
    by = {m.name: m for m in evaluate(record(_approach(2.0, 15.0, settles=False)))}
    assert not by[JUDGED_HOLD_CHECK].passed  # 14.9 s from its first sample to its last
    assert by["stability.max_settling_time_s"].unknown
    assert verdict(list(by.values())) is Verdict.INCONCLUSIVE
    # One sample longer, it could fail settling, and does.
    by = {m.name: m for m in evaluate(record(_approach(2.0, 15.1, settles=False)))}
    assert by[JUDGED_HOLD_CHECK].passed
    assert not by["stability.max_settling_time_s"].passed
    assert verdict(list(by.values())) is Verdict.FAIL


def test_a_short_hold_that_never_settled_leaves_settling_unknown():
    # A judged 30 s hold that settles, then a 5 s hold (the run cut at its end) that never
    # does: on main at 87f5a55 settling read 5 s, a pass, and so did the run.
    force = _approach(3.0, 30.0, settles=True) + _approach(1.0, 5.0, settles=False, setpoint=20.0)
    setpoint = [30.0] * 300 + [20.0] * 50
    by = {m.name: m for m in evaluate(record(force, setpoint=setpoint))}
    assert by[JUDGED_HOLD_CHECK].passed
    settling = by["stability.max_settling_time_s"]
    assert settling.unknown and not settling.judged and settling.at_s == pytest.approx(30.0)
    assert "settling unknown" in settling.detail and "never settled" in settling.detail
    assert "20 ± 2 lbf from t = 30.0 s" in settling.detail
    assert "3 s" in settling.detail  # the judged hold's own settling, still shown
    assert verdict(list(by.values())) is Verdict.INCONCLUSIVE
    # The same short hold settled: judged as it is, and the run passes.
    force = _approach(3.0, 30.0, settles=True) + _approach(2.0, 5.0, settles=True, setpoint=20.0)
    by = {m.name: m for m in evaluate(record(force, setpoint=setpoint))}
    assert by["stability.max_settling_time_s"].passed
    assert by["stability.max_settling_time_s"].judged
    assert verdict(list(by.values())) is Verdict.PASS


def test_a_short_unsettled_hold_does_not_hide_another_hold_failing_settling():
    # A 30 s hold that settles only at 20 s, then a short one that never settles: the run fails.
    force = _approach(20.0, 30.0, settles=True) + _approach(1.0, 5.0, settles=False, setpoint=20.0)
    setpoint = [30.0] * 300 + [20.0] * 50
    by = {m.name: m for m in evaluate(record(force, setpoint=setpoint))}
    settling = by["stability.max_settling_time_s"]
    assert not settling.passed and settling.value == pytest.approx(20.0)
    assert verdict(list(by.values())) is Verdict.FAIL


def test_the_longest_judged_hold_counts_not_the_whole_run():
    # 20 s of run, but a setpoint step every 5 s: no hold in which settling could fail.
    force = [30.0] * 200
    setpoint = [30.0 if (k // 50) % 2 == 0 else 31.0 for k in range(200)]
    force = [35.0 if k % 50 == 0 else f for k, f in enumerate(force)]
    hold = {m.name: m for m in evaluate(record(force, setpoint=setpoint))}[JUDGED_HOLD_CHECK]
    assert hold.value == pytest.approx(4.9) and not hold.passed
    assert hold.extra["holds"] == 4 and hold.extra["judged_holds"] == 4


def test_an_empty_record_is_too_short():
    from hil.checks import evidence, resolve_limits

    (hold,) = evidence.measure(record([]), resolve_limits())
    assert hold.value == 0 and not hold.passed and "no sample" in hold.detail


def _m(name, ok):
    spec = SPECS[name]
    return Measurement(name, 0.0, spec.unit, spec.default, Outcome.PASS if ok else Outcome.FAIL)


def test_too_short_stops_a_pass_not_a_failure():
    short = _m(JUDGED_HOLD_CHECK, False)
    assert verdict([short, _m("valves.interlock_violations", True)]) is Verdict.INCONCLUSIVE
    # What a short run saw fail, failed.
    assert verdict([short, _m("valves.interlock_violations", False)]) is Verdict.FAIL
    # A check whose answer is unknown stops a pass, not a failure.
    unknown = Measurement.unknown_answer("stability.max_settling_time_s", "s", None, "cut off")
    assert verdict([unknown, _m("valves.interlock_violations", True)]) is Verdict.INCONCLUSIVE
    assert verdict([unknown, _m("valves.interlock_violations", False)]) is Verdict.FAIL
    # The record's length judges no controller: alone it passes nothing.
    assert verdict([_m(JUDGED_HOLD_CHECK, True)]) is Verdict.INCONCLUSIVE
    # The other "cannot judge" cases stay as they were.
    assert verdict([short, _m("timing.bench_schedule_error_p99_us", False),
                    _m("valves.interlock_violations", False)]) is Verdict.INCONCLUSIVE


def test_a_run_cut_before_its_last_hold_entered_the_band_is_unknown_not_failed():
    # A judged 30 s hold that settles, then the run cut 3 s into a hold the force never
    # reached: on main at 87f5a55 its time in band read 0, a failure of what was never judged.
    force = _approach(3.0, 30.0, settles=True) + [25.0] * 30
    setpoint = [30.0] * 300 + [20.0] * 30
    by = {m.name: m for m in evaluate(record(force, setpoint=setpoint))}
    assert by["stability.max_settling_time_s"].unknown
    in_band = by["stability.min_time_in_band"]
    assert in_band.judged and in_band.passed and in_band.at_s == pytest.approx(0.0)
    assert verdict(list(by.values())) is Verdict.INCONCLUSIVE
    # Nothing else to judge it on: unknown too, with why.
    by = {m.name: m for m in evaluate(record([25.0] * 30, setpoint=20.0),
                                      {JUDGED_HOLD_CHECK: 1.0})}
    assert by["stability.min_time_in_band"].unknown
    assert "never entered the band" in by["stability.min_time_in_band"].detail


def test_hil_run_says_which_check_is_unknown(tmp_path, capsys):
    from hil.cli import main

    # paper-step cut 2.5 s after its first step (the bound lowered so that the step is judged):
    # the force is still on its way to the new band.
    code = main(["run", "--no-dashboard", "--html", "off", "--duration", "55", "--limit",
                 f"{JUDGED_HOLD_CHECK}=2", "--out", str(tmp_path / "r")])
    out = " ".join(capsys.readouterr().out.split())
    assert code == 2, out
    assert "unknown stability.max_settling_time_s: settling unknown" in out
    assert "verdict: inconclusive" in out
