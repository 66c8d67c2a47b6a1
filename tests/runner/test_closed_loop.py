"""The closed loop on the virtual bus: the stubs pass, broken controllers fail the right check."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import uuid

import can
import misbehaving
import pytest

from hil.checks import Outcome, Verdict
from hil.errors import ControllerError
from hil.runner.run import RunOptions, run_bench
from tests.judged import QUICK_STEP


def channel() -> str:
    return f"test-{uuid.uuid4().hex[:8]}"


def outcome(result, name):
    return result.check(name).outcome


def test_kalman_holds_the_tightest_band_and_writes_its_files(tmp_path):
    result = run_bench(RunOptions(controller="kf", deadband_lbf=1.25, out_dir=tmp_path, seed=3))
    assert result.verdict is Verdict.PASS, result.summary()
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["verdict"] == "pass"
    assert report["clock"] == "fast"
    assert report["durations"]["simulated_s"] == pytest.approx(315.0)
    names = {c["name"] for c in report["checks"]}
    for expected in ("timing.response_latency_p99_ms", "timing.missed_replies",
                     "timing.counter_mismatches", "timing.heartbeat_period_max_s",
                     "timing.bench_schedule_error_p99_us", "stability.max_overshoot_lbf",
                     "stability.max_settling_time_s", "stability.min_time_in_band",
                     "stability.rms_error_lbf", "stability.limit_cycle_segments",
                     "valves.interlock_violations", "valves.max_opens_per_min",
                     "valves.min_on_time_s", "valves.duty_cycle", "gas.waste_ratio",
                     "gas.cylinder_remaining_fraction", "plant.off_bottom_s",
                     "estimate.rms_error_lbf"):
        assert expected in names
    lines = (tmp_path / "trace.csv").read_text().splitlines()
    assert lines[0].startswith("t_s,setpoint_lbf,deadband_lbf,force_true_lbf,force_measured_lbf,"
                               "estimate_lbf,fill,vent")
    assert len(lines) == 1 + 3150
    frames = list(can.LogReader(str(tmp_path / "bus.blf")))
    ids = {m.arbitration_id for m in frames}
    assert {0x080, 0x100, 0x101, 0x700} <= ids
    assert sum(m.arbitration_id == 0x100 for m in frames) == 3150
    assert sum(m.arbitration_id == 0x101 for m in frames) == 3150


def test_moving_average_limit_cycles_at_the_tightest_band():
    result = run_bench(RunOptions(controller="ma", deadband_lbf=1.25, seed=3))
    assert result.verdict is Verdict.FAIL
    cycle = result.check("stability.limit_cycle_segments")
    assert cycle.outcome is Outcome.FAIL and cycle.value >= 3
    assert all(0.1 <= f <= 0.4 for f in cycle.extra["peak_hz"])  # the notes' ≈ 0.24 Hz
    assert outcome(result, "valves.max_opens_per_min") is Outcome.FAIL
    assert result.check("gas.waste_ratio").value > 4
    # The bus and the bench were fine: only the controller is blamed.
    assert outcome(result, "timing.missed_replies") is Outcome.PASS
    assert outcome(result, "valves.interlock_violations") is Outcome.PASS


def test_fast_runs_are_bit_reproducible(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    for out in (a, b):
        run_bench(RunOptions(controller="kf", deadband_lbf=2.5, seed=11, duration_s=60,
                             out_dir=out))
    def body(path):
        return [",".join(r.split(",")[:12]) for r in (path / "trace.csv").read_text().splitlines()]
    assert body(a) == body(b)  # everything but the wall-clock latency columns
    c = tmp_path / "c"
    run_bench(RunOptions(controller="kf", deadband_lbf=2.5, seed=12, duration_s=60, out_dir=c))
    assert body(a) != body(c)


def test_chattering_controller_fails_valve_wear():
    ch = channel()
    with misbehaving.Chatterer(ch):
        result = run_bench(RunOptions(controller="external", bus=f"virtual:{ch}",
                                      duration_s=120))
    m = result.check("valves.max_opens_per_min")
    assert m.outcome is Outcome.FAIL and m.value >= 100
    assert "busiest 60 s window" in m.summary()
    assert outcome(result, "valves.interlock_violations") is Outcome.PASS


def test_controller_opening_both_valves_fails_the_interlock():
    ch = channel()
    with misbehaving.BothOpen(ch):
        result = run_bench(RunOptions(controller="external", bus=f"virtual:{ch}",
                                      duration_s=30))
    m = result.check("valves.interlock_violations")
    assert m.outcome is Outcome.FAIL
    assert m.value == 6  # frames 25, 75, ... of 300
    assert m.at_s == pytest.approx(2.5 + 0.01)
    assert result.verdict is Verdict.FAIL


def test_controller_that_stops_answering_is_reported_not_hung():
    ch = channel()
    with misbehaving.GoesSilent(ch, after=100):
        result = run_bench(RunOptions(controller="external", bus=f"virtual:{ch}",
                                      duration_s=60, reply_timeout_s=0.05))
    failures = result.check("controller.failures")
    assert failures.outcome is Outcome.FAIL
    assert failures.at_s == pytest.approx(10.9, abs=0.05)  # the 10th missed frame
    assert "stopped answering" in failures.detail
    missed = result.check("timing.missed_replies")
    assert missed.value == 500 and missed.at_s == pytest.approx(10.0)
    # Waiting 0.05 s for each of the 500 would take 25 s; it takes ~1 s.
    assert result.loop.wall_s < missed.value * 0.05 / 2


def test_late_controller_fails_response_latency():
    ch = channel()
    with misbehaving.AnswersLate(ch, delay_s=0.06):
        result = run_bench(RunOptions(controller="external", bus=f"virtual:{ch}",
                                      duration_s=3))
    m = result.check("timing.response_latency_p99_ms")
    assert m.outcome is Outcome.FAIL
    assert m.value >= 60


def test_controller_without_the_reply_contract_cannot_run_fast():
    ch = channel()
    with misbehaving.WrongCounter(ch), pytest.raises(ControllerError) as caught:
        run_bench(RunOptions(controller="external", bus=f"virtual:{ch}", duration_s=30,
                             reply_timeout_s=0.05))
    message = str(caught.value)
    assert "reply contract" in message and "--realtime" in message


def test_no_controller_on_the_bus_is_a_clear_error():
    with pytest.raises(ControllerError, match="Is the controller on this bus"):
        run_bench(RunOptions(controller="external", bus=f"virtual:{channel()}",
                             duration_s=30, reply_timeout_s=0.02))


def test_malformed_frames_are_counted_and_never_stop_the_loop():
    ch = channel()
    with misbehaving.Garbage(ch):
        result = run_bench(RunOptions(controller="external", bus=f"virtual:{ch}",
                                      duration_s=20))
    rejected = result.report["bus"]["rejected"]
    assert rejected == {"crc": 10, "length": 10, "unknown_id": 10}
    assert result.check("bus.rejected_frames").value == 30
    assert result.check("timing.missed_replies").value == 0
    assert result.loop.record.samples == 200


@pytest.mark.wallclock
def test_realtime_run_keeps_wall_clock_and_measures_itself():
    result = run_bench(RunOptions(controller="kf", deadband_lbf=2.5, fast=False, duration_s=3))
    assert result.report["clock"] == "realtime"
    assert result.loop.wall_s >= 2.9
    sched = result.check("timing.bench_schedule_error_p99_us")
    assert math.isfinite(sched.value) and sched.value >= 0
    assert result.check("timing.missed_replies").value <= 1
    assert result.check("timing.response_latency_p99_ms").value < 50
    assert result.report["scheduling"]  # says whether SCHED_FIFO was granted
    assert result.verdict in (Verdict.PASS, Verdict.INCONCLUSIVE)


def test_hil_run_cli_exit_codes_and_clear_errors(tmp_path):
    hil = [sys.executable, "-m", "hil"]
    ok = subprocess.run([*hil, "run", "--scenario", str(QUICK_STEP), "--controller", "kf",
                         "--deadband", "2.5", "--out", str(tmp_path / "ok"),
                         "--no-dashboard"],
                        capture_output=True, text=True, timeout=60)
    assert ok.returncode == 0, ok.stdout + ok.stderr
    assert "verdict: pass" in ok.stdout
    bad = subprocess.run([*hil, "run", "--controller", "ma", "--deadband", "1.25",
                          "--out", str(tmp_path / "bad"), "--no-dashboard"],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 1
    assert "FAIL stability.limit_cycle_segments" in bad.stdout
    unknown = subprocess.run([*hil, "run", "--scenario", "no-such", "--no-dashboard"],
                             capture_output=True, text=True, timeout=60)
    assert unknown.returncode == 3
    assert "no scenario named 'no-such'; known:" in unknown.stderr
    assert "Traceback" not in unknown.stderr


def test_a_short_limit_cycling_run_still_writes_valid_json(tmp_path):
    # Too short a hold for a spectrum: peak_hz is NaN, which JSON cannot carry.
    result = run_bench(RunOptions(controller="ma", deadband_lbf=1.25, duration_s=6, seed=3,
                                  out_dir=tmp_path))
    report = json.loads((tmp_path / "report.json").read_text())
    cycle = next(c for c in report["checks"] if c["name"] == "stability.limit_cycle_segments")
    assert cycle["outcome"] == "fail" and cycle["extra"]["peak_hz"] == [None]
    assert report["bus"]["log"] == "bus.blf"
    assert result.verdict is Verdict.FAIL
