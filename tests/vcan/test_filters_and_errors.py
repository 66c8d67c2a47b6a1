"""Kernel receive filters (CAN_RAW_FILTER) and error frames (CAN_RAW_ERR_FILTER) on vcan0."""

from __future__ import annotations

import can
import pytest
from vcan_helpers import RECV_TIMEOUT, recv_all

pytestmark = pytest.mark.vcan


def _std(can_id: int, data: bytes = b"\x00") -> can.Message:
    return can.Message(arbitration_id=can_id, data=data, is_extended_id=False)


def test_kernel_filter_passes_only_matching_ids(make_bus):
    tx = make_bus()
    rx = make_bus(can_filters=[{"can_id": 0x100, "can_mask": 0x7F0, "extended": False}])
    assert rx._is_filtered, "filters fell back to software: the kernel refused CAN_RAW_FILTER"

    for can_id in (0x105, 0x205, 0x10A, 0x0FF, 0x10F):
        tx.send(_std(can_id))
    tx.send(can.Message(arbitration_id=0x105, data=b"\x00", is_extended_id=True))

    got = recv_all(rx)

    assert [(m.arbitration_id, m.is_extended_id) for m in got] == [
        (0x105, False),
        (0x10A, False),
        (0x10F, False),
    ]


def test_filters_can_be_changed_while_open(make_bus):
    tx, rx = make_bus(), make_bus()
    rx.set_filters([{"can_id": 0x1, "can_mask": 0x7FF, "extended": False}])
    tx.send(_std(0x2))
    tx.send(_std(0x1))
    assert [m.arbitration_id for m in recv_all(rx)] == [0x1]

    rx.set_filters([{"can_id": 0x2, "can_mask": 0x7FF, "extended": False}])
    tx.send(_std(0x1))
    tx.send(_std(0x2))
    assert [m.arbitration_id for m in recv_all(rx)] == [0x2]

    rx.set_filters(None)  # back to everything
    tx.send(_std(0x1))
    tx.send(_std(0x2))
    assert [m.arbitration_id for m in recv_all(rx)] == [0x1, 0x2]


def test_error_frames_reach_buses_that_want_them(make_bus):
    tx = make_bus()
    wants = make_bus()
    ignores = make_bus(ignore_rx_error_frames=True)
    # Error frames pass CAN_RAW_ERR_FILTER, not the id filters: a filtered bus still sees them.
    filtered = make_bus(can_filters=[{"can_id": 0x700, "can_mask": 0x7FF, "extended": False}])

    # CAN_ERR_CRTL (0x004) with data[1] = CAN_ERR_CRTL_RX_WARNING (0x04).
    tx.send(
        can.Message(
            arbitration_id=0x004,
            is_error_frame=True,
            data=[0, 0x04, 0, 0, 0, 0, 0, 0],
            is_extended_id=False,
        )
    )
    tx.send(_std(0x055))  # an ordinary frame after it

    err = wants.recv(timeout=RECV_TIMEOUT)
    assert err is not None and err.is_error_frame
    assert err.arbitration_id == 0x004 and err.data[1] == 0x04

    assert [m.is_error_frame for m in recv_all(ignores)] == [False], (
        "ignore_rx_error_frames=True still delivered an error frame"
    )
    got = recv_all(filtered)
    assert [m.is_error_frame for m in got] == [True]
