"""python-can ``send_periodic`` on socketcan, which hands the cycle to the kernel's BCM.

Function, not timing: the guest runs under software emulation, so the checks on rates are
loose and the counts that BCM fixes (``duration`` gives an exact frame count) are exact.
"""

from __future__ import annotations

import itertools
import time

import can
import pytest
from vcan_helpers import RECV_TIMEOUT, recv_all, recv_n

pytestmark = pytest.mark.vcan

PERIOD = 0.05


def _frame(data: bytes, can_id: int = 0x1F0) -> can.Message:
    return can.Message(arbitration_id=can_id, data=data, is_extended_id=False)


def test_periodic_frames_arrive_and_stop_when_stopped(make_bus):
    tx, rx = make_bus(), make_bus()
    task = tx.send_periodic(_frame(b"\x11\x22"), period=PERIOD)
    try:
        got = recv_n(rx, 5, timeout=RECV_TIMEOUT + 5 * PERIOD)
    finally:
        task.stop()

    assert len(got) == 5, f"only {len(got)} periodic frames in {RECV_TIMEOUT}s"
    assert all(m.arbitration_id == 0x1F0 and bytes(m.data) == b"\x11\x22" for m in got)
    gaps = [b.timestamp - a.timestamp for a, b in itertools.pairwise(got)]
    assert all(gap > 0 for gap in gaps), "periodic frames out of order or duplicated"

    recv_all(rx)  # whatever was in flight when stop() ran
    assert rx.recv(timeout=4 * PERIOD) is None, "frames still arrive after task.stop()"


def test_duration_sends_an_exact_count(make_bus):
    tx, rx = make_bus(), make_bus()
    duration = 0.5
    expected = int(duration / PERIOD)  # python-can gives BCM this count, then no more
    tx.send_periodic(_frame(b"\x01"), period=PERIOD, duration=duration)

    got = recv_all(rx, quiet=max(1.0, 4 * PERIOD))

    assert len(got) == expected


def test_modify_data_changes_the_frames_on_the_fly(make_bus):
    tx, rx = make_bus(), make_bus()
    task = tx.send_periodic(_frame(b"old"), period=PERIOD)
    try:
        assert recv_n(rx, 1), "no periodic frame at all"
        task.modify_data(_frame(b"new"))
        got = recv_n(rx, 1, match=lambda m: bytes(m.data) == b"new")
    finally:
        task.stop()

    assert got, "modify_data never showed up on the bus"


def test_a_sequence_of_frames_cycles_in_order(make_bus):
    tx, rx = make_bus(), make_bus()
    seq = [_frame(bytes([i])) for i in range(3)]
    task = tx.send_periodic(seq, period=PERIOD)
    try:
        got = recv_n(rx, 7)
    finally:
        task.stop()

    values = [m.data[0] for m in got]
    start = values[0]
    assert values == [(start + i) % 3 for i in range(7)]


def test_two_tasks_with_different_ids_run_side_by_side(make_bus):
    tx, rx = make_bus(), make_bus()
    fast = tx.send_periodic(_frame(b"f", can_id=0x1A0), period=PERIOD)
    slow = tx.send_periodic(_frame(b"s", can_id=0x1B0), period=4 * PERIOD)
    seen: list[can.Message] = []

    def second_slow(msg: can.Message) -> bool:
        seen.append(msg)
        return sum(m.arbitration_id == 0x1B0 for m in seen) == 2

    t0 = time.monotonic()
    try:
        done = recv_n(rx, 1, match=second_slow, timeout=RECV_TIMEOUT + 8 * PERIOD)
    finally:
        fast.stop()
        slow.stop()

    assert done, f"slow task did not send 2 frames in {time.monotonic() - t0:.1f}s"
    ids = [m.arbitration_id for m in seen]
    assert set(ids) == {0x1A0, 0x1B0}
    assert ids.count(0x1A0) > ids.count(0x1B0), "the faster task should have sent more"
