"""``hil check`` judges a recorded run again from its files alone; ``hil replay`` plays a bus log
onto a real (python-can virtual) bus; ``hil devices`` says what is here."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import threading
import time
import uuid

import can
import pytest

from firmware_stub.node import ControllerNode
from hil.cli import main
from hil.observer import BusObserver
from hil.protocol import LoadCell, Setpoint, load_codec
from hil.recorded import load
from hil.replay import replay
from hil.runner.run import RunOptions, run_bench

CODEC = load_codec()
LOADCELL, SETPOINT = CODEC.frame_id(LoadCell), CODEC.frame_id(Setpoint)


def _same_as_report(measurements, report) -> None:
    mine = {m.name: m for m in measurements}
    assert set(mine) == {c["name"] for c in report["checks"]}
    for check in report["checks"]:
        m = mine[check["name"]]
        assert m.outcome.value == check["outcome"], check["name"]
        # (at_s is not compared: the bus log keeps times to the nanosecond, and where several
        # gaps or openings tie, e.g. every heartbeat 1 s apart, which is "the worst" may differ)
        if check["value"] is None:
            assert not math.isfinite(m.value), check["name"]
        else:
            assert m.value == pytest.approx(check["value"], rel=1e-6, abs=1e-6), check["name"]


@pytest.mark.parametrize(("controller", "deadband", "scenario", "duration", "bus_log"), [
    ("kf", 5.0, "paper-step", 60, "bus.blf"),
    ("ma", 1.25, "paper-step", 110, "bus.blf"),  # fails: limit cycles, valve wear, gas
    ("kf", 2.5, "payload-change", 170, "bus.asc"),  # holds cut by payload, another log format
])
def test_hil_check_reproduces_the_runs_own_report(tmp_path, capsys, controller, deadband,
                                                  scenario, duration, bus_log):
    out = tmp_path / "run"
    result = run_bench(RunOptions(scenario=scenario, controller=controller,
                                  deadband_lbf=deadband, duration_s=duration, seed=4,
                                  out_dir=out, bus_log=bus_log))
    report = json.loads((out / "report.json").read_text())
    run = load(out)
    assert run.bus_log.name == bus_log and run.notes == []
    measurements, verdict = run.judge()
    _same_as_report(measurements, report)
    assert verdict.value == report["verdict"] == result.verdict.value
    code = main(["check", str(out)])
    printed = capsys.readouterr().out
    assert code == {"pass": 0, "fail": 1, "inconclusive": 2}[report["verdict"]]
    assert f"verdict: {report['verdict']}" in printed
    assert f"same as the run's report.json: {len(report['checks'])} checks" in printed
    for check in report["checks"]:
        if not check["name"].startswith("estimate."):
            assert check["name"] in printed


def test_hil_check_of_a_bus_log_judges_what_the_bus_can_tell(tmp_path, capsys):
    out = tmp_path / "run"
    run_bench(RunOptions(controller="ma", deadband_lbf=1.25, duration_s=110, seed=4,
                         out_dir=out))
    report = {c["name"]: c for c in json.loads((out / "report.json").read_text())["checks"]}
    run = load(out / "bus.blf")
    assert not run.has_true_force and "only a bus log" in run.notes[0]
    measurements, _ = run.judge()
    mine = {m.name: m for m in measurements}
    # Judged from the bus alike: the valves, the replies, the heartbeats, the estimate.
    for name in ("valves.interlock_violations", "valves.max_opens_per_min",
                 "valves.min_on_time_s", "valves.duty_cycle", "timing.missed_replies",
                 "timing.counter_mismatches", "timing.heartbeat_period_max_s",
                 "controller.failures", "estimate.max_overshoot_lbf", "estimate.rms_error_lbf",
                 "estimate.limit_cycle_segments"):
        assert mine[name].value == pytest.approx(report[name]["value"], rel=1e-6), name
        assert mine[name].outcome.value == report[name]["outcome"], name
    # Not judged: what needs the plant. Said, not failed.
    unjudged = [m for m in measurements if "not on the bus" in m.detail]
    assert {m.name for m in unjudged} == {n for n in report if n.startswith(
        ("stability.", "gas.", "faults.")) or n == "plant.off_bottom_s"}
    assert all(m.outcome.value == "info" and math.isnan(m.value) for m in unjudged)
    code = main(["check", str(out / "bus.blf")])
    printed = capsys.readouterr().out
    assert code == 1  # the valves chatter: that much the bus shows
    # 10 need the plant, 1 needs a fault, 1 a stretch without LoadCells (the fail-safe), 1 the
    # bench's own send times (timing.loadcell_gap_max_s); a fast run's log also leaves the
    # reply latency unjudged (its replies are stamped at the modelled latency, issue 10).
    assert "not judged (14)" in printed and "needs the true plant force" in printed
    assert "modelled latency" in printed
    assert "verdict: fail (of the checks that could be judged)" in printed


def test_hil_check_says_what_is_wrong_with_a_folder_that_is_no_run(tmp_path, capsys):
    (tmp_path / "trace.csv").write_text("a,b\n1,2\n")
    assert main(["check", str(tmp_path)]) == 3
    assert "not a bench trace" in capsys.readouterr().err
    assert main(["check", str(tmp_path / "nothing.blf")]) == 3


@pytest.fixture
def recorded(tmp_path):
    out = tmp_path / "short"
    run_bench(RunOptions(controller="kf", deadband_lbf=2.5, duration_s=3, out_dir=out))
    return out / "bus.blf"


def _collect(bus: can.BusABC, until_quiet_s: float = 0.3) -> list[can.Message]:
    got = []
    while (msg := bus.recv(until_quiet_s)) is not None:
        got.append(msg)
    return got


def test_replay_of_frames_the_log_does_not_hold_is_a_setup_error(recorded, capsys):
    # 0x7FF is no frame of the bench's log: sending nothing and exiting 0 would leave a
    # watcher judging an empty bus.
    code = main(["replay", str(recorded), "--bus", "virtual:replay-none", "--fast",
                 "--frames", "0x7FF"])
    err = capsys.readouterr().err
    assert code == 3 and "--frames 0x7FF: no frame of" in err


@pytest.mark.wallclock
def test_replay_sends_every_frame_in_order_fast_and_in_real_time(recorded, capsys):
    logged = list(can.LogReader(str(recorded)))
    channel = f"replay-{uuid.uuid4().hex[:8]}"
    with can.Bus(interface="virtual", channel=channel) as listener:
        start = time.perf_counter()
        assert main(["replay", str(recorded), "--bus", f"virtual:{channel}", "--fast"]) == 0
        fast_s = time.perf_counter() - start
        fast = _collect(listener)
        start = time.perf_counter()
        assert main(["replay", str(recorded), "--bus", f"virtual:{channel}"]) == 0
        real_s = time.perf_counter() - start
        real = [(m.timestamp, m) for m in _collect(listener)]  # virtual: stamped when sent
    printed = capsys.readouterr().out
    assert f"replayed {len(logged)} frames" in printed
    for got in (fast, [m for _, m in real]):
        assert [(m.arbitration_id, bytes(m.data)) for m in got] == [
            (m.arbitration_id, bytes(m.data)) for m in logged]
    span = logged[-1].timestamp - logged[0].timestamp
    assert 2.5 < span < 3.1
    # Judged by when the frames went out (the virtual bus stamps them), not by how long the
    # command took, which on a loaded machine is mostly start-up: --fast sends back to back
    # (milliseconds for the whole log), paced they spread over the log's span; span / 2 is an
    # order of magnitude and more from both.
    assert fast[-1].timestamp - fast[0].timestamp < span / 2 < real[-1][0] - real[0][0]
    assert fast_s < real_s  # the same start-up, plus ~2.9 s of pacing
    # the recorded spacing is kept: the last LoadCell came about 2.9 s after the first
    loadcells = [t for t, m in real if m.arbitration_id == LOADCELL]
    assert 0.5 < (loadcells[-1] - loadcells[0]) / (span - 0.01) < 2


@pytest.mark.wallclock
def test_replay_of_the_bench_side_drives_a_controller_that_a_bystander_judges(recorded):
    """The paper's use of a log: play the recorded load cell at a controller and watch it."""
    channel = f"replay-{uuid.uuid4().hex[:8]}"
    stub_bus = can.Bus(interface="virtual", channel=channel)
    node = ControllerNode(stub_bus, controller="kf", deadband_lbf=2.5, codec=CODEC).start()
    observer = BusObserver(CODEC, clock="arrival", description="test")
    watch_bus = can.Bus(interface="virtual", channel=channel)
    notifier = can.Notifier(watch_bus, [observer], timeout=0.05)
    try:
        with can.Bus(interface="virtual", channel=channel) as player:
            stats = replay(recorded, player, realtime=False, gap_s=0.002,
                           ids={LOADCELL, SETPOINT})
        time.sleep(0.3)
    finally:
        notifier.stop()
        node.stop()
        stub_bus.shutdown()
        watch_bus.shutdown()
    loadcells = sum(1 for m in can.LogReader(str(recorded)) if m.arbitration_id == LOADCELL)
    assert stats.by_id[LOADCELL] == loadcells and set(stats.by_id) == {LOADCELL, SETPOINT}
    assert stats.skipped > 0  # the recorded controller's own frames were left out
    observer.finish()
    record = observer.record()
    assert record.samples == loadcells
    # Every one answered: in time, or (a loaded machine delaying the stub past the next frame,
    # 2 ms later) late, which the observer counts instead of pairing.
    unanswered = int(math.fsum(math.isnan(x) for x in record.latency_s))
    assert unanswered == observer.late_replies and unanswered < loadcells / 2
    assert record.heartbeat_t_s.size >= 2


@pytest.mark.wallclock
def test_replay_stops_when_asked(recorded):
    channel = f"replay-{uuid.uuid4().hex[:8]}"
    stop = threading.Event()
    with can.Bus(interface="virtual", channel=channel) as bus:
        asked = []
        timer = threading.Timer(0.5, lambda: (asked.append(time.perf_counter()), stop.set()))
        timer.start()
        stats = replay(recorded, bus, realtime=True, stop=stop)
        returned = time.perf_counter()
        timer.cancel()
    assert stats.stopped and 0 < stats.sent < sum(1 for _ in can.LogReader(str(recorded)))
    # Stopped at the next frame (< 0.1 s apart), not at the end of the log, 2.4 s later.
    assert returned - asked[0] < 1.0


# wallclock: a fast run whose controller is a process needs a pass, and the reply latency it is
# judged on is the host's (hil.study.engine.WALL_CLOCK_CHECKS) even on the simulated clock.
@pytest.mark.wallclock
def test_hil_devices_lists_what_is_here_and_what_works_anyway():
    result = subprocess.run([sys.executable, "-m", "hil", "devices", "--timeout", "2"],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    out = result.stdout
    assert "python-can detects" in out
    assert "virtual:NAME" in out  # python-can always detects its virtual bus
    assert "serial ports (pyserial)" in out or "no serial ports found" in out
    for spec in ("virtual:hil", "slcan-pty", "udp_multicast:239.74.163.2"):
        assert spec in out
    assert "Traceback" not in result.stderr and "Could not import" not in result.stderr
