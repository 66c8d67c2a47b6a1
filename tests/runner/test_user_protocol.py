"""The bench and the stub over a user's own DBC and mapping (issue 10, "The user's protocol").

The paper's suite (paper-step: kf at 1.25 and 5 lbf, ma at 5 lbf) passes against the stub
speaking fixtures/vbs-alt.dbc (29-bit IDs, Motorola signals in newtons, 4-bit counters, an enum
valve command, a CRC-16 over the ID); reply contracts other than the echo leave the checks they
cannot feed unjudged, with the reason, and never pass a run on their own.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import can
import pytest

from hil.checks import Measurement, Outcome, Verdict, at_most, verdict
from hil.errors import ConfigError
from hil.paths import fixtures_dir
from hil.runner.run import RunOptions, run_bench
from tests.judged import QUICK_STEP

ALT = {"dbc": fixtures_dir() / "vbs-alt.dbc", "mapping": fixtures_dir() / "vbs-alt.toml"}
DATA = Path(__file__).parents[1] / "protocol" / "data"
FD_MUX = {"dbc": DATA / "vbs-fd-mux.dbc", "mapping": DATA / "vbs-fd-mux.toml"}


@pytest.mark.parametrize(("controller", "deadband"), [("kf", 1.25), ("kf", 5.0), ("ma", 5.0)])
def test_paper_suite_passes_over_the_alt_dbc(controller, deadband, tmp_path):
    result = run_bench(RunOptions(scenario="paper-step", controller=controller,
                                  deadband_lbf=deadband, out_dir=tmp_path, **ALT))
    assert result.verdict is Verdict.PASS, result.summary()
    assert result.report["protocol"]["mapping"].endswith("vbs-alt.toml")
    assert not result.loop.record.not_judged  # the alt protocol has every role
    frames = list(can.LogReader(str(tmp_path / "bus.blf")))
    ids = {(m.arbitration_id, m.is_extended_id) for m in frames}
    assert ids == {(0x18FF1020, True), (0x18FF2010, True), (0x18FF3030, True),
                   (0x18FF4010, True)}
    assert result.loop.rejected.total() == 0
    assert result.check("timing.missed_replies").value == 0


def test_a_reply_without_echo_is_judged_on_what_it_sends(tmp_path):
    result = run_bench(RunOptions(scenario=str(QUICK_STEP), controller="ma", deadband_lbf=5.0,
                                  out_dir=tmp_path, **FD_MUX))
    assert result.verdict is Verdict.PASS, result.summary()
    unjudged = {m.name: m for m in result.measurements if m.name in result.loop.record.not_judged}
    assert set(unjudged) == {"timing.counter_mismatches", "timing.heartbeat_period_max_s"}
    heartbeat = unjudged["timing.heartbeat_period_max_s"]
    assert heartbeat.outcome is Outcome.INFO and not heartbeat.judged
    assert "no heartbeat (status) message is mapped" in heartbeat.detail
    assert result.check("timing.missed_replies").judged  # "any" reply still times each one
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["record"]["not_judged"]["timing.counter_mismatches"].startswith(
        "vbs-fd-mux.toml: the reply contract is any")


def _event_mapping(tmp_path) -> Path:
    path = tmp_path / "event.toml"
    path.write_text((fixtures_dir() / "vbs.toml").read_text().replace(
        'reply = "echo"', 'reply = "event"'))
    return path


def test_event_driven_needs_real_time(tmp_path):
    with pytest.raises(ConfigError, match=r"reply contract is event .* real time only"):
        run_bench(RunOptions(duration_s=5, mapping=_event_mapping(tmp_path)))


@pytest.mark.wallclock
def test_event_driven_is_judged_on_the_applied_valves(tmp_path):
    result = run_bench(RunOptions(scenario="paper-step", controller="ma", deadband_lbf=5.0,
                                  fast=False, duration_s=6, mapping=_event_mapping(tmp_path)))
    not_judged = result.loop.record.not_judged
    assert {"timing.response_latency_p99_ms", "timing.missed_replies",
            "timing.counter_mismatches"} <= set(not_judged)
    missed = result.check("timing.missed_replies")
    assert not missed.judged and "event" in missed.detail
    # The stub sends a command only when it changes: none of them is unsolicited.
    assert result.check("bus.unsolicited_commands").value == 0
    assert result.loop.record.samples == 60
    assert result.verdict in (Verdict.PASS, Verdict.INCONCLUSIVE)  # the guest may be late
    assert result.check("valves.interlock_violations").judged


def test_nothing_judged_is_inconclusive_never_a_pass():
    info = Measurement.unjudged("timing.missed_replies", "count", None, "no reply contract")
    assert verdict([]) is Verdict.INCONCLUSIVE
    assert verdict([info]) is Verdict.INCONCLUSIVE
    schedule = Measurement.judge("timing.bench_schedule_error_p99_us", 0.0, "us", at_most(1e3))
    assert verdict([info, schedule]) is Verdict.INCONCLUSIVE  # it judges the bench only
    passed = Measurement.judge("valves.duty_cycle", 0.1, "ratio", at_most(0.5))
    assert verdict([info, passed]) is Verdict.PASS


@pytest.mark.netns
def test_alt_dbc_across_processes_over_udp_multicast(netns, tmp_path):
    """The stub as its own process speaking the alt DBC (--dbc/--mapping passed on), fast and
    in real time, over udp_multicast inside a private network namespace."""
    # The real-time run asserts the protocol, not the timing: 4 s (40 frames each way, 4
    # heartbeats, every one decoded through the alt DBC) does that as well as a longer one.
    for clock, duration in (("--fast", "60"), ("--realtime", "4")):
        out = tmp_path / clock.strip("-")
        done = subprocess.run(
            ["ip", "netns", "exec", netns, sys.executable, "-m", "hil", "run",
             "--controller", "kf", "--deadband", "1.25", "--bus", "udp_multicast:239.74.163.3",
             "--duration", duration, clock, "--dbc", str(ALT["dbc"]),
             "--mapping", str(ALT["mapping"]), "--out", str(out), "--no-dashboard"],
            capture_output=True, text=True, timeout=300)
        report = json.loads((out / "report.json").read_text())
        assert "as a process" in report["controller"]["description"]
        assert report["protocol"]["dbc"].endswith("vbs-alt.dbc")
        checks = {c["name"]: c for c in report["checks"]}
        assert sum(report["bus"]["rejected"].values()) == 0, report["bus"]["rejected"]
        assert checks["bus.unsolicited_commands"]["value"] == 0
        if clock == "--fast":
            # The reply latency is wall clock even here: a loaded guest fails it (265 ms seen);
            # what the protocol decides is that every reply came and the plant was held.
            assert checks["timing.missed_replies"]["value"] == 0, done.stdout + done.stderr
            assert checks["stability.min_time_in_band"]["outcome"] == "pass"
            assert checks["valves.interlock_violations"]["outcome"] == "pass"
        else:
            # Real time on a loaded two-core guest misses replies with either DBC (seen with
            # fixtures/vbs.dbc too, at a load of 11): this asserts the protocol, not the timing.
            assert checks["timing.missed_replies"]["value"] < 0.5 * report["samples"], (
                done.stdout + done.stderr)


def _pairing(contract: str):
    from hil.checks.builder import RecordBuilder
    from hil.runner.pairing import ReplyPairing

    builder = RecordBuilder("realtime", 0.1, 2.0, 30.0)
    finished: list = []
    return ReplyPairing(builder, finished.append, contract=contract), builder, finished


def _row(t_s: float):
    from hil.trace import TraceRow

    nan = float("nan")
    return TraceRow(t_s=t_s, setpoint_lbf=30.0, deadband_lbf=1.25, force_true_lbf=30.0,
                    force_measured_lbf=30.2, estimate_lbf=nan, fill=False, vent=False,
                    off_bottom=False, wet_weight_lbf=60.0, cylinder_air_kg=2.0,
                    air_per_buoyancy_kg_per_lbf=0.00086, latency_s=nan, schedule_error_s=0.0)


def test_any_contract_pairs_the_first_command_of_the_period():
    from hil.protocol import ValveCmd

    pairing, builder, _ = _pairing("any")
    pairing.sent(0, _row(0.0), sent_s=10.0, k=0)
    row = pairing.reply(ValveCmd(fill=True, vent=False), 10.004)
    assert row is not None and row.fill and abs(row.latency_s - 0.004) < 1e-9
    assert pairing.reply(ValveCmd(fill=False, vent=False), 10.05) is None
    assert builder.unsolicited_commands == {"second_command_in_the_period": 1}


def test_event_contract_finishes_each_sample_and_awaits_nothing():
    from hil.protocol import ValveCmd, ValveMode

    pairing, builder, finished = _pairing("event")
    pairing.sent(0, _row(0.0), sent_s=10.0, k=0)
    assert len(finished) == 1 and not pairing.pending
    assert pairing.reply(ValveCmd(fill=True, vent=False), 10.3) is None
    assert pairing.reply(ValveCmd(fill=True, vent=False, mode=ValveMode.WATCHDOG), 10.4) is None
    assert builder.unsolicited_commands == {"watchdog_with_a_valve_open": 1}
    pairing.expire(None)
    assert pairing.missed == 0


def test_a_mode_less_close_echoing_an_answered_counter_is_the_watchdog_close():
    from hil.protocol import ValveCmd

    pairing, builder, _ = _pairing("echo")
    pairing.sent(4, _row(0.0), sent_s=10.0, k=0)
    assert pairing.reply(ValveCmd(fill=True, vent=False, echo_counter=4), 10.01) is not None
    assert pairing.reply(ValveCmd(fill=False, vent=False, echo_counter=4), 10.6) is None
    assert pairing.watchdog_closes == 1 and not builder.unsolicited_commands
    # With a valve open it is no close: unsolicited.
    assert pairing.reply(ValveCmd(fill=True, vent=False, echo_counter=4), 10.7) is None
    assert builder.unsolicited_commands == {"counter_already_answered": 1}


def test_hil_check_judges_a_bus_log_of_the_alt_dbc_through_its_mapping(tmp_path):
    run_bench(RunOptions(scenario="paper-step", controller="kf", deadband_lbf=5.0,
                         duration_s=60, out_dir=tmp_path / "run", **ALT))
    log = str(tmp_path / "run" / "bus.blf")
    base = [sys.executable, "-m", "hil", "check", log]
    done = subprocess.run([*base, "--dbc", str(ALT["dbc"]), "--mapping", str(ALT["mapping"])],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "600 samples" in done.stdout
    # Read as fixtures/vbs.dbc the log holds nothing to judge: an error, never a pass.
    done = subprocess.run(base, capture_output=True, text=True, timeout=120)
    assert done.returncode == 3 and "nothing to judge" in done.stderr


@pytest.mark.wallclock
def test_an_event_driven_bus_with_no_controller_on_it_does_not_pass(tmp_path):
    # No reply is owed and no status is mapped: a hold at the vehicle's own force is in band
    # with no controller at all. The run must say nothing showed a controller on the bus.
    text = _event_mapping(tmp_path).read_text()
    path = tmp_path / "event-no-status.toml"
    path.write_text(text[:text.index("[status]")])
    hold = tmp_path / "hold.toml"
    hold.write_text('duration_s = 3.0\ndeadband_lbf = 5.0\n[setpoint]\nkind = "steps"\n'
                    'steps = [[0.0, 45.0]]\n')
    channel = f"event-nobody-{id(tmp_path)}"
    result = run_bench(RunOptions(scenario=hold, controller="external", fast=False,
                                  bus=f"virtual:{channel}", mapping=path))
    assert result.verdict.value != "pass"
    failure = result.check("controller.failures")
    assert failure.outcome.value == "fail" and "nothing shows a controller" in failure.detail
