"""The whole loop with the stub as a separate process: slcan over a pseudo-terminal, and
udp_multicast inside a private network namespace; Ctrl-C and a controller killed mid-run."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time

import can
import pytest

from hil.checks import Outcome, Verdict
from hil.runner.run import RunOptions, run_bench


# wallclock: a fast run whose controller is a process needs a pass, and the reply latency it is
# judged on is the host's (hil.study.engine.WALL_CLOCK_CHECKS) even on the simulated clock.
@pytest.mark.wallclock
def test_slcan_pty_fast_run_passes():
    result = run_bench(RunOptions(controller="kf", deadband_lbf=2.5, bus="slcan-pty",
                                  duration_s=70))
    assert result.report["bus"]["spec"].startswith("slcan:/dev/pts/")
    assert "as a process" in result.report["controller"]["description"]
    assert result.verdict is Verdict.PASS, result.summary()
    assert result.check("timing.missed_replies").value == 0


@pytest.mark.wallclock
def test_killed_controller_is_reported_with_when_and_how():
    from hil.runner import controller as cut

    started: list = []
    original = cut.StubProcess.start

    def remember(self, *args, **kwargs):
        original(self, *args, **kwargs)
        started.append(self)

    stop_killer = threading.Event()

    def killer():
        while not started and not stop_killer.wait(0.05):
            pass
        time.sleep(2.0)
        if started:
            os.kill(started[0].pid, signal.SIGKILL)

    cut.StubProcess.start = remember
    thread = threading.Thread(target=killer)
    thread.start()
    try:
        result = run_bench(RunOptions(controller="kf", deadband_lbf=2.5, bus="slcan-pty",
                                      fast=False, duration_s=5))
    finally:
        cut.StubProcess.start = original
        stop_killer.set()
        thread.join()
    failures = result.check("controller.failures")
    assert failures.outcome is Outcome.FAIL
    assert "killed by SIGKILL" in failures.detail
    # When it happened (killed ~2 s in), not at the end of the 5 s run: load only delays the
    # kill and its notice, so no tighter window holds on a shared machine.
    assert 0.0 < failures.at_s < 5.0
    # Fail, or inconclusive if the loaded machine made the bench itself late: never a pass.
    assert result.verdict in (Verdict.FAIL, Verdict.INCONCLUSIVE)
    assert result.check("timing.missed_replies").value > 5


@pytest.mark.wallclock
def test_ctrl_c_keeps_everything_recorded(tmp_path):
    out = tmp_path / "run"
    process = subprocess.Popen(
        [sys.executable, "-m", "hil", "run", "--controller", "kf", "--realtime",
         "--out", str(out), "--no-dashboard"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 30
    while not (out / "trace.csv").exists() and time.monotonic() < deadline:
        time.sleep(0.1)
    time.sleep(2.5)
    process.send_signal(signal.SIGINT)
    stdout, stderr = process.communicate(timeout=30)
    assert process.returncode == 130, stdout + stderr
    report = json.loads((out / "report.json").read_text())
    assert report["verdict"] == "aborted" and report["aborted"] is True
    rows = (out / "trace.csv").read_text().splitlines()[1:]
    assert 15 <= len(rows) <= 60
    assert report["samples"] == len(rows)
    frames = list(can.LogReader(str(out / "bus.blf")))
    assert sum(m.arbitration_id == 0x100 for m in frames) >= len(rows)
    assert "Traceback" not in stderr


@pytest.mark.netns
def test_udp_multicast_across_processes_inside_a_private_netns(netns, tmp_path):
    links = subprocess.run(["ip", "-n", netns, "-o", "link"], capture_output=True, text=True,
                           check=True).stdout
    assert [line.split(":")[1].strip() for line in links.splitlines()] == ["lo"]
    out = tmp_path / "udp"
    result = subprocess.run(
        ["ip", "netns", "exec", netns, sys.executable, "-m", "hil", "run", "--controller",
         "kf", "--deadband", "2.5", "--bus", "udp_multicast:239.74.163.2", "--duration", "70",
         "--out", str(out), "--no-dashboard"],
        capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr
    report = json.loads((out / "report.json").read_text())
    assert report["bus"]["spec"] == "udp_multicast:239.74.163.2"
    assert "as a process" in report["controller"]["description"]
    assert report["verdict"] == "pass"
