"""On udp_multicast the bus log holds each frame once, with who sent it, as on every transport.

python-can's udp_multicast loops every frame back to its sender: the bench hears its own LoadCell
and Setpoint frames as if another node had sent them. On edf1828 (before this) it logged them a
second time, as received: ``bus.blf`` held 10401 records for 6933 frames, and ``hil check
R/bus.blf`` found 3150 missed replies where ``hil check R`` found none. Read back here with
python-can's own readers, not the bench's.
"""

from __future__ import annotations

import json
import subprocess
import sys
from collections import Counter

import can
import pytest

pytestmark = pytest.mark.netns

GROUP = "239.74.163.161"
BENCH_IDS = {0x100, 0x080}  # LoadCell, Setpoint
CONTROLLER_IDS = {0x101, 0x700}  # ValveCmd, ControllerStatus


def _in_netns(netns: str, *args: str, timeout: float = 180) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", "netns", "exec", netns, sys.executable, "-m", "hil", *args],
                          capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize(("bus_log", "channel"), [("bus.blf", 0), ("bus.log", "can0")])
def test_a_udp_multicast_run_logs_each_frame_once_with_its_sender(netns, tmp_path, bus_log,
                                                                   channel):
    out = tmp_path / "run"
    done = _in_netns(netns, "run", "--controller", "kf", "--deadband", "2.5", "--bus",
                     f"udp_multicast:{GROUP}", "--duration", "70", "--out", str(out),
                     "--bus-log", bus_log, "--no-dashboard")
    assert done.returncode == 0, done.stdout + done.stderr
    report = json.loads((out / "report.json").read_text())
    bus = report["bus"]
    assert bus["own_frames_seen"] > 0  # the bus did loop the bench's frames back
    frames = list(can.LogReader(str(out / bus_log)))
    # The bench's frames once each (as sent), the controller's once each (as received).
    controller_sent = bus["frames_received"] - bus["own_frames_seen"]
    assert len(frames) == bus["frames_sent"] + controller_sent
    ids = Counter(m.arbitration_id for m in frames)
    assert ids[0x100] == report["samples"] == 700
    assert ids[0x101] == 700 and ids[0x700] == 70
    assert sum(ids[i] for i in BENCH_IDS) == bus["frames_sent"]
    # Direction from who sent it, one channel for the one bus.
    assert {m.is_rx for m in frames if m.arbitration_id in BENCH_IDS} == {False}
    assert {m.is_rx for m in frames if m.arbitration_id in CONTROLLER_IDS} == {True}
    assert {m.channel for m in frames} == {channel}
    if bus_log == "bus.blf":
        # The same run, judged again by hil check from its folder and from its bus log alone
        # (one run for both: a namespace and two processes cost seconds each).
        _hil_check_of_the_bus_log_agrees_with_the_run(out, tmp_path)


def _hil_check_of_the_bus_log_agrees_with_the_run(out, tmp_path) -> None:
    judged = {}
    for name, target in (("run", out), ("log", out / "bus.blf")):
        result = subprocess.run([sys.executable, "-m", "hil", "check", str(target), "--json",
                                 str(tmp_path / f"{name}.json")],
                                capture_output=True, text=True, timeout=120)
        assert result.returncode == 0, result.stdout + result.stderr
        document = json.loads((tmp_path / f"{name}.json").read_text())
        judged[name] = {c["name"]: c for c in document["checks"]}
    for check in ("timing.missed_replies", "timing.counter_mismatches", "valves.max_opens_per_min",
                  "timing.heartbeat_period_max_s"):
        assert judged["log"][check]["value"] == pytest.approx(judged["run"][check]["value"]), check
    assert judged["log"]["timing.missed_replies"]["value"] == 0
