"""The stub as a separate process: over an slcan pseudo-terminal, and its command line."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import can
import pytest
from stub_helpers import CODEC, BenchSide, kf_warmup_samples

from hil.bus import open_bus
from hil.protocol import ControllerState, ControllerStatus, LoadCell, ValveMode


@pytest.fixture
def slcan_stub(spawn_stub):
    stub = spawn_stub(["--slcan-pty", "--controller", "kf", "--setpoint", "0", "--deadband", "1"])
    first = stub.readline()
    assert first.startswith("slcan device: /dev/pts/"), first
    path = first.removeprefix("slcan device: ")
    assert stub.readline().startswith("firmware-stub ready")
    bus = open_bus(f"slcan:{path}@500000")
    try:
        yield stub, BenchSide(bus)
    finally:
        _close_host(bus)


def _close_host(bus) -> None:
    """Shut the host side down; if the stub has gone, its final 'C' fails like an unplugged
    adapter's would, and the serial port still gets closed."""
    if bus._is_shutdown:
        return
    try:
        bus.shutdown()
    except can.CanError:
        bus.serialPortOrig.close()


def test_exchange_over_slcan_pty_with_pythons_can_slcan_driver(slcan_stub):
    stub, bench = slcan_stub
    for _ in range(kf_warmup_samples() - 1):  # the Kalman filter converges before it acts
        reply, _ = bench.step(20.0)
        assert reply.mode is ValveMode.REGULATE and not (reply.fill or reply.vent)
    statuses = []
    for _ in range(30):
        expected = bench.counter
        reply, before = bench.step(20.0)
        assert reply.echo_counter == expected
        assert reply.mode is ValveMode.REGULATE and reply.fill and not reply.vent
        statuses += before
    assert len(statuses) == 3 and all(  # the first frame's, then every 10th after it
        s.state is ControllerState.RUN for s in statuses)
    assert [s.counter for s in statuses] == sorted(s.counter for s in statuses)
    # a corrupted frame travels the same way, is counted and not answered
    good = CODEC.encode(LoadCell(force_lbf=20.0, counter=bench.counter))
    data = bytearray(good.data)
    data[7] ^= 0x5A
    bench.send(can.Message(arbitration_id=0x100, is_extended_id=False, data=data))
    bench.expect_silence(0.2)
    statuses = [f for _ in range(10) for f in bench.step(20.0)[1]]
    assert isinstance(statuses[-1], ControllerStatus) and statuses[-1].rejected_crc == 1
    _close_host(bench.bus)
    assert stub.stop(signal.SIGTERM) == 0
    assert "Traceback" not in stub.stderr()


def test_sigint_stops_the_stub_cleanly(slcan_stub):
    stub, bench = slcan_stub
    bench.step(0.0)
    _close_host(bench.bus)
    assert stub.stop(signal.SIGINT) == 0
    assert "Traceback" not in stub.stderr()


def _run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "firmware_stub", *args],
        capture_output=True,
        text=True,
        timeout=60,
        stdin=subprocess.DEVNULL,
    )


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--deadband", "-1"], "argument --deadband: must be >= 0"),
        (["--deadband", "wide"], "argument --deadband: not a float"),
        (["--controller", "pid"], "invalid choice: 'pid'"),
        (["--kf-r", "0"], "argument --kf-r: must be > 0"),
        (["--bus", "virtual:a", "--slcan-pty"], "not allowed with argument"),
    ],
)
def test_bad_options_exit_2_with_a_reason_and_no_traceback(args, needle):
    result = _run_cli(*args)
    assert result.returncode == 2
    assert needle in result.stderr
    assert "Traceback" not in result.stderr


def test_a_bus_that_cannot_be_opened_exits_1_with_what_to_do():
    result = _run_cli("--bus", "slcan:/dev/ttyHILNOSUCH0")
    assert result.returncode == 1
    assert result.stderr.startswith("firmware-stub: error: slcan:/dev/ttyHILNOSUCH0:")
    assert "Traceback" not in result.stderr
    result = _run_cli("--bus", "nosuchbus:x")
    assert result.returncode == 1 and "socketcan" in result.stderr  # the names python-can knows


def test_a_second_host_can_open_the_same_stub_after_the_first_closed(slcan_stub):
    stub, bench = slcan_stub
    for _ in range(12):
        bench.step(5.0)
    port = bench.bus.serialPortOrig.port
    _close_host(bench.bus)  # sends C: the stub closes the channel, reports nothing more
    time.sleep(0.7)  # a new run starts after the watchdog (0.5 s) has tripped...
    second = BenchSide(open_bus(f"slcan:{port}@500000"))
    try:
        second.counter = 0  # ...so it may start its counter afresh
        reply, before = second.step(5.0)
    finally:
        _close_host(second.bus)
    # the first thing the new host hears is the answer (and the heartbeat that goes with the
    # first frame of a run): nothing stale from the closed channel, no watchdog frame
    assert [type(f) for f in before] == [ControllerStatus]
    assert before[0].state is ControllerState.RUN and not before[0].watchdog_tripped
    assert reply.echo_counter == 0 and reply.mode is ValveMode.REGULATE
    assert stub.stop() == 0
