"""udp_multicast loops the bench's own frames back to it: an echo is told from another sender's
frame on the same ID by content, so a second LoadCell sender is foreign, never counted among
the bench's own frames (issue 13). Inside a private network namespace, as the other
udp_multicast tests."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import pytest

pytestmark = pytest.mark.netns

GROUP = "239.74.163.152"

# The bench (hil run, its stub a process) and, in this process, a second LoadCell sender that
# sends one frame with counter 200 after each of the bench's LoadCells.
SECOND_SENDER = f"""
    import json, subprocess, sys, threading
    from hil.bus import open_bus
    from hil.protocol import LoadCell, load_codec

    codec = load_codec()
    bus = open_bus("udp_multicast:{GROUP}")
    stop = threading.Event()
    sent = 0

    def answer():
        global sent
        while not stop.is_set():
            msg = bus.recv(0.05)
            if msg is None or msg.arbitration_id != 0x100:
                continue
            if codec.decode(msg).counter == 200:
                continue  # its own, looped back
            bus.send(codec.encode(LoadCell(35.0, 200)))
            sent += 1

    thread = threading.Thread(target=answer, daemon=True)
    thread.start()
    run = subprocess.run([sys.executable, "-m", "hil", "run", "--controller", "kf", "--bus",
                          "udp_multicast:{GROUP}", "--duration", "5", "--out", sys.argv[1],
                          "--no-dashboard"], capture_output=True, text=True, timeout=120)
    stop.set()
    thread.join(5)
    bus.shutdown()
    print(json.dumps({{"rc": run.returncode, "stderr": run.stderr[-2000:], "sent": sent}}))
"""


def test_a_second_loadcell_sender_on_udp_multicast_is_foreign_not_an_echo(netns, tmp_path):
    out = tmp_path / "run"
    result = subprocess.run(
        ["ip", "netns", "exec", netns, sys.executable, "-c", textwrap.dedent(SECOND_SENDER),
         str(out)], capture_output=True, text=True, timeout=180)
    assert result.returncode == 0, result.stderr
    got = json.loads(result.stdout)
    assert "Traceback" not in got["stderr"], got["stderr"]
    report = json.loads((out / "report.json").read_text())
    bus = report["bus"]
    checks = {c["name"]: c for c in report["checks"]}
    assert report["verdict"] == "fail" and got["rc"] == 1
    foreign = checks["bus.foreign_frames"]
    assert foreign["outcome"] == "fail"
    assert 10 <= foreign["value"] <= got["sent"]
    assert report["record"]["foreign_frames"] == {"LoadCell": foreign["value"]}
    # Only the bench's own frames are its echoes: each at most once, none of the other's.
    assert bus["own_frames_seen"] <= bus["frames_sent"]
    missed = checks["timing.missed_replies"]
    if missed["outcome"] == "fail":
        assert "LoadCell frames from another sender" in missed["detail"]
