"""The stub as a separate process over python-can's udp_multicast, in a private network namespace.

The namespace holds nothing but loopback, with the multicast route on it, so not one datagram can
reach a real interface. Both the stub and the bench-side driver run inside it (``ip netns exec``);
the namespace is deleted afterwards, whatever happened.
"""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import subprocess
import sys
import textwrap
import uuid

import pytest

pytestmark = pytest.mark.netns

GROUP = "239.74.163.2"


def _why_not() -> str | None:
    if os.geteuid() != 0:
        return "creating a network namespace needs root"
    if shutil.which("ip") is None:
        return "no `ip` command (iproute2) to create a network namespace"
    if importlib.util.find_spec("msgpack") is None:
        return "python-can's udp_multicast needs msgpack: pip install 'python-can[multicast]'"
    return None


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, timeout=30)


@pytest.fixture
def netns():
    reason = _why_not()
    if reason:
        pytest.skip(reason)
    name = f"hil-test-{uuid.uuid4().hex[:8]}"
    try:
        _ip("netns", "add", name)
    except subprocess.CalledProcessError as error:
        pytest.skip(f"cannot create a network namespace here: {error.stderr.decode().strip()}")
    try:
        _ip("-n", name, "link", "set", "lo", "up")
        _ip("-n", name, "link", "set", "lo", "multicast", "on")
        _ip("-n", name, "route", "add", "224.0.0.0/4", "dev", "lo")
        links = subprocess.run(
            ["ip", "-n", name, "-o", "link"], capture_output=True, text=True, check=True
        ).stdout
        assert [line.split(":")[1].strip() for line in links.splitlines()] == ["lo"]
        yield name
    finally:
        subprocess.run(["ip", "netns", "del", name], capture_output=True, timeout=30)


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
