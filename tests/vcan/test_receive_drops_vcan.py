"""SocketCAN: frames the kernel drops from a full CAN_RAW receive queue are counted, to the frame.

The receiving bus does not read while another socket on vcan0 sends more frames than its queue
holds; :mod:`hil.bus.drops` must count every frame that is not waiting to be read.
"""

from __future__ import annotations

import time

import can
import pytest

from hil.bus.drops import DropCounter, receive_drops

pytestmark = pytest.mark.vcan

SENT = 3000


def test_a_full_can_raw_queue_counts_every_frame_it_drops(make_bus):
    tx, rx = make_bus(), make_bus()
    assert receive_drops(rx) is not None, "python-can's SocketCAN socket was not found"
    drops = DropCounter(rx)
    for seq in range(SENT):
        tx.send(can.Message(arbitration_id=0x7F0, data=seq.to_bytes(8, "little"),
                            is_extended_id=False))
        if seq % 100 == 99:
            # Let the kernel's per-CPU backlog (netdev_max_backlog) empty into the sockets:
            # a frame dropped there never reaches a socket and no socket can count it.
            time.sleep(0.002)
    dropped = drops.read()
    queued = 0
    while (msg := rx.recv(0.2)) is not None:
        queued += msg.arbitration_id == 0x7F0
    assert dropped > 0, f"the queue held all {SENT} frames; send more"
    assert dropped + queued == SENT, (dropped, queued)
