"""Two SocketCAN buses on vcan0 exchange frames through the real kernel CAN stack."""

from __future__ import annotations

import time

import can
import pytest
from vcan_helpers import RECV_TIMEOUT, recv_n

pytestmark = pytest.mark.vcan


def test_standard_frame_goes_from_one_bus_to_the_other(make_bus, vcan_channel):
    tx, rx = make_bus(), make_bus()
    before = time.time()
    tx.send(can.Message(arbitration_id=0x123, data=b"\xde\xad\xbe\xef", is_extended_id=False))

    msg = rx.recv(timeout=RECV_TIMEOUT)

    assert msg is not None, "frame sent on one socket never reached the other"
    assert msg.arbitration_id == 0x123
    assert not msg.is_extended_id
    assert msg.dlc == 4
    assert bytes(msg.data) == b"\xde\xad\xbe\xef"
    assert not msg.is_error_frame and not msg.is_remote_frame and not msg.is_fd
    assert msg.channel == vcan_channel
    # Kernel receive timestamps (SO_TIMESTAMPNS) are wall-clock seconds.
    assert before - 1.0 <= msg.timestamp <= time.time() + 1.0


def test_extended_and_remote_frames_keep_their_flags(make_bus):
    tx, rx = make_bus(), make_bus()
    tx.send(can.Message(arbitration_id=0x18FF50E5, data=[1, 2, 3], is_extended_id=True))
    tx.send(can.Message(arbitration_id=0x7FF, is_remote_frame=True, dlc=6, is_extended_id=False))

    ext, rtr = recv_n(rx, 2)

    assert ext.is_extended_id and ext.arbitration_id == 0x18FF50E5
    assert bytes(ext.data) == b"\x01\x02\x03"
    assert rtr.is_remote_frame and not rtr.is_extended_id
    assert rtr.arbitration_id == 0x7FF and rtr.dlc == 6


def test_a_burst_arrives_complete_and_in_order(make_bus):
    tx, rx = make_bus(), make_bus()
    count = 200
    for i in range(count):
        tx.send(can.Message(arbitration_id=0x200, data=i.to_bytes(2, "big"), is_extended_id=False))

    got = recv_n(rx, count)

    assert [int.from_bytes(m.data, "big") for m in got] == list(range(count))


def test_frames_flow_both_ways(make_bus):
    a, b = make_bus(), make_bus()
    a.send(can.Message(arbitration_id=0x10, data=b"ping", is_extended_id=False))
    ping = b.recv(timeout=RECV_TIMEOUT)
    assert ping is not None and bytes(ping.data) == b"ping"

    b.send(can.Message(arbitration_id=0x11, data=b"pong", is_extended_id=False))
    pong = a.recv(timeout=RECV_TIMEOUT)
    assert pong is not None and pong.arbitration_id == 0x11 and bytes(pong.data) == b"pong"


def test_can_fd_frame_with_64_bytes(make_bus):
    tx, rx = make_bus(fd=True), make_bus(fd=True)
    payload = bytes(range(64))
    tx.send(
        can.Message(
            arbitration_id=0x321,
            data=payload,
            is_fd=True,
            bitrate_switch=True,
            is_extended_id=False,
        )
    )

    msg = rx.recv(timeout=RECV_TIMEOUT)

    assert msg is not None
    assert msg.is_fd and msg.bitrate_switch
    assert msg.dlc == 64 and bytes(msg.data) == payload


def test_notifier_delivers_to_a_listener(make_bus):
    tx, rx = make_bus(), make_bus()
    reader = can.BufferedReader()
    notifier = can.Notifier(rx, [reader], timeout=0.1)
    try:
        tx.send(can.Message(arbitration_id=0x42, data=b"\x07", is_extended_id=False))
        msg = reader.get_message(timeout=RECV_TIMEOUT)
    finally:
        notifier.stop()

    assert msg is not None and msg.arbitration_id == 0x42 and bytes(msg.data) == b"\x07"


def test_a_log_written_from_vcan_reads_back(make_bus, tmp_path):
    """Frames captured off vcan0 into an ASC log (tmp_path must be writable in the guest)."""
    tx, rx = make_bus(), make_bus()
    sent = [
        can.Message(arbitration_id=0x300 + i, data=[i] * (i + 1), is_extended_id=False)
        for i in range(5)
    ]
    for msg in sent:
        tx.send(msg)
    path = tmp_path / "capture.asc"
    with can.Logger(str(path)) as log:
        for msg in recv_n(rx, len(sent)):
            log(msg)

    back = list(can.LogReader(str(path)))

    assert [(m.arbitration_id, bytes(m.data)) for m in back] == [
        (m.arbitration_id, bytes(m.data)) for m in sent
    ]
