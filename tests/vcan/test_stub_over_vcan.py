"""The firmware stub as a separate process on real SocketCAN: ``python -m firmware_stub --bus
socketcan:vcan0``, the bench side through ``hil.bus.open_bus("socketcan:vcan0")``.

Every LoadCell frame gets one ValveCmd that echoes its counter; a frame with a bad CRC is
counted and not answered; the watchdog closes the valves when LoadCell frames stop. The guest
is slow (qemu software emulation), so the stub's watchdog is widened to 2 s: this checks the
protocol over the kernel's CAN stack, not latency.
"""

from __future__ import annotations

import time
from collections.abc import Iterator

import can
import pytest
from vcan_helpers import Stub, running_stub

from hil.bus import open_bus
from hil.protocol import (
    ControllerStatus,
    FrameError,
    LoadCell,
    ValveCmd,
    ValveMode,
    load_codec,
)

pytestmark = pytest.mark.vcan

CODEC = load_codec()
WATCHDOG_S = 2.0
REPLY_TIMEOUT_S = 10.0


@pytest.fixture
def stub(vcan_channel, tmp_path) -> Iterator[Stub]:
    args = [
        "--bus", f"socketcan:{vcan_channel}",
        # The moving average acts on its first sample; the Kalman filter waits ~4 s to
        # converge (firmware_stub/controllers.py), and this test answers from frame 0.
        "--controller", "ma",
        "--setpoint", "0",
        "--deadband", "1",
        "--watchdog", str(WATCHDOG_S),
    ]  # fmt: skip
    with running_stub(args, tmp_path / "stub.err") as child:
        assert vcan_channel in child.ready, child.ready
        yield child


@pytest.fixture
def bench(vcan_channel) -> Iterator[can.BusABC]:
    bus = open_bus(f"socketcan:{vcan_channel}")
    try:
        yield bus
    finally:
        bus.shutdown()


def _decode(msg: can.Message):
    try:
        return CODEC.decode(msg)
    except FrameError:
        return None


def _exchange(bench: can.BusABC, frame: LoadCell) -> tuple[ValveCmd, list]:
    """Send one LoadCell; its ValveCmd, and the other decodable frames that came first."""
    bench.send(CODEC.encode(frame))
    before, end = [], time.monotonic() + REPLY_TIMEOUT_S
    while (left := end - time.monotonic()) > 0:
        msg = bench.recv(left)
        if msg is None:
            break
        decoded = _decode(msg)
        if isinstance(decoded, ValveCmd):
            return decoded, before
        if decoded is not None:
            before.append(decoded)
    raise AssertionError(f"no ValveCmd for {frame} within {REPLY_TIMEOUT_S} s (got {before})")


def _frames(bench: can.BusABC, duration_s: float) -> list:
    out, end = [], time.monotonic() + duration_s
    while (left := end - time.monotonic()) > 0:
        msg = bench.recv(left)
        if msg is not None and (decoded := _decode(msg)) is not None:
            out.append(decoded)
    return out


def test_stub_process_answers_each_loadcell_over_vcan0(stub, bench):
    statuses = []
    for counter in range(25):
        reply, before = _exchange(bench, LoadCell(force_lbf=20.0, counter=counter))
        assert reply.echo_counter == counter
        # 20 lbf above a 0 +/- 1 lbf band: too heavy, so Fill, never both valves.
        assert reply.mode is ValveMode.REGULATE and reply.fill and not reply.vent
        statuses += [f for f in before if isinstance(f, ControllerStatus)]
    assert statuses, "no ControllerStatus heartbeat came over vcan0"

    # A corrupted frame crosses the kernel the same way, is counted and not answered.
    good = CODEC.encode(LoadCell(force_lbf=20.0, counter=25))
    data = bytearray(good.data)
    data[7] ^= 0x5A
    bench.send(can.Message(arbitration_id=good.arbitration_id, is_extended_id=False, data=data))
    assert not [f for f in _frames(bench, 0.5) if isinstance(f, ValveCmd)]
    counter, rejected = 25, []
    while not rejected and counter < 50:
        _, before = _exchange(bench, LoadCell(force_lbf=20.0, counter=counter))
        rejected = [f.rejected_crc for f in before if isinstance(f, ControllerStatus)]
        counter += 1
    assert rejected and all(n == 1 for n in rejected), (
        f"the bad-CRC frame was not counted once in the next heartbeat: {rejected}"
    )

    # LoadCell frames stop: the watchdog closes both valves once.
    tripped, end = [], time.monotonic() + WATCHDOG_S + REPLY_TIMEOUT_S
    while not tripped and (left := end - time.monotonic()) > 0:
        tripped = [f for f in _frames(bench, min(left, 0.5)) if isinstance(f, ValveCmd)]
    assert tripped, f"no watchdog ValveCmd within {WATCHDOG_S + REPLY_TIMEOUT_S} s"
    assert tripped[0].mode is ValveMode.WATCHDOG
    assert not tripped[0].fill and not tripped[0].vent
    assert tripped[0].echo_counter == counter - 1

    assert stub.stop() == 0, stub.stderr()
    assert "Traceback" not in stub.stderr()


@pytest.mark.parametrize(("bus_log", "channel"), [("bus.blf", 0), ("bus.log", "can0")])
def test_the_bench_logs_who_sent_each_frame_over_vcan0(stub, vcan_channel, tmp_path, bus_log,
                                                       channel):
    # python-can marks every frame a SocketCAN socket receives from this host is_rx False
    # (the kernel's MSG_DONTROUTE for local senders): on edf1828 the bench logged the
    # controller's frames as Tx, and named the channel vcan0. The verdict is not judged here
    # (the guest is slow); who sent what, and one channel, are.
    from hil.runner.run import RunOptions, run_bench

    out = tmp_path / "run"
    run_bench(RunOptions(controller="external", bus=f"socketcan:{vcan_channel}", fast=False,
                         duration_s=5, out_dir=out, bus_log=bus_log))
    frames = list(can.LogReader(str(out / bus_log)))
    controller_ids = {CODEC.frame_id(ValveCmd), CODEC.frame_id(ControllerStatus)}
    controller = [m for m in frames if m.arbitration_id in controller_ids]
    bench = [m for m in frames if m.arbitration_id not in controller_ids]
    assert controller, "the stub answered nothing"
    assert {m.is_rx for m in bench} == {False}
    assert {m.is_rx for m in controller} == {True}
    assert {m.channel for m in frames} == {channel}


def test_fd_frames_reach_bench_and_stub_and_are_counted_over_vcan0(stub, bench, vcan_channel):
    """Both ends open SocketCAN for CAN FD (``open_bus``), so a 64-byte FD frame on a bench ID
    is delivered and counted as RejectedLength (docs/protocol.md), not dropped by the kernel
    uncounted (issue 10)."""
    sender = can.Bus(interface="socketcan", channel=vcan_channel, fd=True)
    try:
        fd_frame = can.Message(arbitration_id=CODEC.frame_id(LoadCell), is_fd=True,
                               is_extended_id=False, data=bytes(64))
        sender.send(fd_frame)
        seen, end = None, time.monotonic() + REPLY_TIMEOUT_S
        while seen is None and time.monotonic() < end:
            msg = bench.recv(0.5)
            if msg is not None and msg.is_fd:
                seen = msg
        assert seen is not None and seen.dlc == 64, "the bench's socket never saw the FD frame"
    finally:
        sender.shutdown()
    counter, lengths = 0, []
    while not any(lengths) and counter < 30:
        _, before = _exchange(bench, LoadCell(force_lbf=20.0, counter=counter))
        lengths = [f.rejected_length for f in before if isinstance(f, ControllerStatus)]
        counter += 1
    assert any(n >= 1 for n in lengths), f"the stub never counted the FD frame: {lengths}"
