"""receive_own_messages and local_loopback on vcan0.

On vcan every frame is a local loopback, so the kernel flags every received frame with
MSG_DONTROUTE and python-can reports ``is_rx == False`` for all of them: count frames, not
``is_rx``, to tell a bus's own echo from a peer's frame.
"""

from __future__ import annotations

import can
import pytest
from vcan_helpers import RECV_TIMEOUT, recv_all

pytestmark = pytest.mark.vcan


def _frame(data: bytes) -> can.Message:
    return can.Message(arbitration_id=0x5A5, data=data, is_extended_id=False)


def test_own_messages_are_not_received_by_default(make_bus):
    tx, peer = make_bus(), make_bus()
    tx.send(_frame(b"own"))

    assert recv_all(tx) == []
    assert [bytes(m.data) for m in recv_all(peer)] == [b"own"]


def test_receive_own_messages_echoes_to_the_sender(make_bus):
    tx, peer = make_bus(receive_own_messages=True), make_bus()
    tx.send(_frame(b"echo"))

    echo = tx.recv(timeout=RECV_TIMEOUT)
    assert echo is not None, "receive_own_messages=True but the sender got no echo"
    assert echo.arbitration_id == 0x5A5 and bytes(echo.data) == b"echo"
    assert [bytes(m.data) for m in recv_all(peer)] == [b"echo"]
    assert recv_all(tx) == [], "the echo came more than once"


def test_own_echo_and_peer_frames_interleave_in_send_order(make_bus):
    a, b = make_bus(receive_own_messages=True), make_bus()
    a.send(_frame(b"a1"))
    b.send(_frame(b"b1"))
    a.send(_frame(b"a2"))

    assert [bytes(m.data) for m in recv_all(a)] == [b"a1", b"b1", b"a2"]


def test_without_local_loopback_no_other_socket_sees_the_frame(make_bus):
    quiet_tx = make_bus(local_loopback=False)
    peer = make_bus()
    quiet_tx.send(_frame(b"gone"))

    assert recv_all(peer) == [], "vcan0 has no wire: with loopback off the frame goes nowhere"
