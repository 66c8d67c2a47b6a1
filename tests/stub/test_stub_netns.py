"""The stub as a separate process over python-can's udp_multicast, in a private network namespace.

The namespace holds nothing but loopback, with the multicast route on it, so not one datagram can
reach a real interface. Both the stub and the bench-side driver run inside it (``ip netns exec``);
the namespace is deleted afterwards, whatever happened.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import pytest

pytestmark = pytest.mark.netns  # the `netns` fixture: tests/conftest.py

GROUP = "239.74.163.2"


DRIVER = textwrap.dedent(
    """
    import json, sys, time
    from hil.bus import open_bus
    from hil.protocol import ControllerStatus, LoadCell, ValveCmd, load_codec

    codec = load_codec()
    bus = open_bus("udp_multicast:GROUP")
    echoes, statuses, fills = [], [], []
    try:
        for k in range(40):
            bus.send(codec.encode(LoadCell(force_lbf=20.0, counter=k)))
            end = time.monotonic() + 3.0
            while time.monotonic() < end:
                msg = bus.recv(end - time.monotonic())
                if msg is None or msg.arbitration_id == 0x100:
                    continue  # multicast loops our own LoadCell back to us
                frame = codec.decode(msg)
                if isinstance(frame, ControllerStatus):
                    statuses.append(frame.rejected_crc + frame.rejected_counter)
                elif isinstance(frame, ValveCmd):
                    echoes.append(frame.echo_counter)
                    fills.append(frame.fill and not frame.vent)
                    break
    finally:
        bus.shutdown()
    json.dump({"echoes": echoes, "statuses": statuses, "fills": fills}, sys.stdout)
    """
).replace("GROUP", GROUP)


def test_exchange_over_udp_multicast_between_processes(netns, spawn_stub):
    stub = spawn_stub(
        ["--bus", f"udp_multicast:{GROUP}", "--controller", "ma", "--setpoint", "0"],
        prefix=["ip", "netns", "exec", netns],
    )
    assert stub.readline().startswith("firmware-stub ready")
    result = subprocess.run(
        ["ip", "netns", "exec", netns, sys.executable, "-c", DRIVER],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert report["echoes"] == list(range(40))
    assert all(report["fills"])  # 20 lbf over a 0 lbf setpoint: too heavy, fill
    assert report["statuses"] == [0] * 4  # the first frame's heartbeat, then every 10th
    assert stub.stop() == 0
    assert "Traceback" not in stub.stderr()
