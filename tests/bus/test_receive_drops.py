"""A receiver that falls behind a flooded bus loses frames in the kernel: counted, never silent.

Each test runs in a private network namespace holding only loopback. A separate process floods
the group with frames on ID 0x7F0 carrying their sequence numbers, while the receiver (a bus
opened by ``open_bus``, ``hil watch``, a real-time ``hil run``) is held still with SIGSTOP, so its
socket's queue overflows for certain, however fast this machine is. Before this, ``hil watch
--log`` lost 27 % of an 8,000 frames/s flood and said nothing: its log and its verdict read as if
every frame had been seen.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import textwrap
import time

import can
import pytest

from tests.judged import QUICK_STEP

pytestmark = pytest.mark.netns

GROUP = "239.74.163.170"
FLOOD_ID = 0x7F0

# A separate process: ``count`` frames as fast as python-can sends them, then how many it sent.
FLOOD = textwrap.dedent(f"""
    import json, sys, can
    from hil.bus import open_bus
    count = int(sys.argv[1])
    bus = open_bus("udp_multicast:{GROUP}")
    for seq in range(count):
        bus.send(can.Message(arbitration_id={FLOOD_ID}, data=seq.to_bytes(8, "little"),
                             is_extended_id=False))
    bus.shutdown()
    print(json.dumps({{"sent": count}}))
""")


def _in(netns: str, *argv: str) -> list[str]:
    return ["ip", "netns", "exec", netns, *argv]


def _flood(netns: str, count: int) -> int:
    done = subprocess.run(_in(netns, sys.executable, "-c", FLOOD, str(count)),
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])["sent"]


def _flood_seen(log) -> int:
    """Distinct flood sequence numbers in a bus log."""
    return len({int.from_bytes(bytes(m.data), "little") for m in can.LogReader(str(log))
                if m.arbitration_id == FLOOD_ID})


def test_the_kernels_drops_are_counted_to_the_frame(netns):
    script = textwrap.dedent(f"""
        import json, subprocess, sys
        from hil.bus import open_bus
        from hil.bus.drops import DropCounter, receive_buffer_bytes
        from hil.bus.multicast import RECEIVE_BUFFER_BYTES
        bus = open_bus("udp_multicast:{GROUP}")
        drops = DropCounter(bus)
        # Nothing reads while the other process sends: the queue overflows.
        flood = subprocess.run([sys.executable, "-c", sys.argv[1], "40000"], check=True,
                               capture_output=True, text=True)
        dropped = drops.read()
        queued = 0
        while (msg := bus.recv(0.2)) is not None:
            queued += msg.arbitration_id == {FLOOD_ID}
        granted = receive_buffer_bytes(bus)
        bus.shutdown()
        rmem_max = int(open("/proc/sys/net/core/rmem_max").read())
        print(json.dumps({{"dropped": dropped, "queued": queued, "granted": granted,
                          "asked": RECEIVE_BUFFER_BYTES, "rmem_max": rmem_max,
                          "after_close": drops.read()}}))
    """)
    done = subprocess.run(_in(netns, sys.executable, "-c", script, FLOOD), capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    got = json.loads(done.stdout)
    # Every frame sent was either read or counted as dropped: not one went missing unsaid.
    assert got["dropped"] > 0 and got["dropped"] + got["queued"] == 40000, got
    assert got["after_close"] == got["dropped"]
    # The queue is the one asked for, as far as the kernel allows (it doubles what it grants).
    assert got["granted"] == 2 * min(got["asked"], got["rmem_max"]), got
    assert got["queued"] > 256, "no bigger than Linux's default queue (256 frames)"


def _hil(netns: str, *args: str) -> subprocess.Popen:
    return subprocess.Popen(_in(netns, sys.executable, "-m", "hil", *args),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _held_still(process: subprocess.Popen, netns: str, count: int) -> int:
    """Flood ``count`` frames while ``process`` is stopped; returns the frames sent."""
    os.kill(process.pid, signal.SIGSTOP)
    try:
        return _flood(netns, count)
    finally:
        os.kill(process.pid, signal.SIGCONT)


def test_a_watch_that_dropped_frames_says_how_many_and_cannot_pass(netns, tmp_path):
    run = _hil(netns, "run", "--realtime", "--controller", "kf", "--deadband", "2.5",
               "--bus", f"udp_multicast:{GROUP}", "--duration", "14", "--no-dashboard",
               "--out", str(tmp_path / "run"))
    log = tmp_path / "watch.blf"
    watch = _hil(netns, "watch", "--bus", f"udp_multicast:{GROUP}", "--no-dashboard",
                 "--duration", "12", "--log", str(log))
    try:
        time.sleep(5.0)  # the watch is judging a closed loop by now
        sent = _held_still(watch, netns, 30000)
        said, _ = watch.communicate(timeout=60)
    finally:
        watch.kill()
        run.communicate(timeout=120)
    assert "Traceback" not in said, said
    found = re.search(r"hil watch: (\d+) frames were dropped", said)
    assert found, said
    dropped = int(found.group(1))
    missing = sent - _flood_seen(log)
    # The flood's frames that are not in the log are among those counted (with the bench's and
    # the controller's own few frames of the stopped seconds).
    assert missing > 0 and missing <= dropped <= missing + 300, (sent, missing, dropped)
    assert re.search(r"bus\.receive_dropped_frames\s.*\bFAIL\b|bus\.receive_dropped_frames.*"
                     r"fail", said, re.IGNORECASE), said
    assert watch.returncode == 2, said  # inconclusive: the record is incomplete


def test_a_run_whose_receiver_dropped_frames_is_inconclusive(netns, tmp_path):
    out = tmp_path / "run"
    run = _hil(netns, "run", "--realtime", "--controller", "kf", "--deadband", "2.5",
               "--bus", f"udp_multicast:{GROUP}", "--duration", "10", "--no-dashboard",
               "--out", str(out))
    try:
        time.sleep(5.0)
        sent = _held_still(run, netns, 30000)
        said, _ = run.communicate(timeout=120)
    finally:
        run.kill()
    assert "Traceback" not in said, said
    report = json.loads((out / "report.json").read_text())
    dropped = report["bus"]["receive_dropped"]
    # The queue holds about 10,000 frames; the rest of the flood was dropped, and counted.
    assert sent - 15000 <= dropped <= sent + 300, (sent, dropped)
    check = {c["name"]: c for c in report["checks"]}["bus.receive_dropped_frames"]
    assert check["value"] == dropped and check["outcome"] == "fail", check
    assert report["verdict"] == "inconclusive"


def test_hil_check_judges_a_run_folder_with_the_drops_its_bench_counted(tmp_path):
    """`hil check RUN` re-judges from the files: a run whose bench dropped frames must not pass
    there either (the count is in report.json; the trace and the bus log cannot show it)."""
    from hil.runner.run import RunOptions, run_bench

    out = tmp_path / "run"
    # A step that judges the controller (record.longest_judged_hold_s), so the run can pass.
    result = run_bench(RunOptions(scenario=str(QUICK_STEP), controller="kf", deadband_lbf=2.5,
                                  seed=1, out_dir=out))
    assert result.verdict.value == "pass"
    path = out / "report.json"
    report = json.loads(path.read_text())
    report["bus"]["receive_dropped"] = 12
    path.write_text(json.dumps(report))
    again = subprocess.run([sys.executable, "-m", "hil", "check", str(out)],
                           capture_output=True, text=True, timeout=120)
    assert again.returncode == 2, again.stdout + again.stderr
    assert "bus.receive_dropped_frames" in again.stdout and "12 frames" in again.stdout


def test_a_socket_closed_before_any_read_is_no_count_not_zero_drops():
    import socket

    from hil.bus.drops import DropCounter

    class SocketcanBus:  # python-can's name: the counter finds the socket at .socket
        def __init__(self):
            self.socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    bus = SocketcanBus()
    counter = DropCounter(bus)
    assert counter.start == 0
    bus.socket.close()
    assert counter.read() is None
    bus.socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    assert counter.read() == 0  # a read that worked
    bus.socket.close()
    assert counter.read() == 0  # the last count read
