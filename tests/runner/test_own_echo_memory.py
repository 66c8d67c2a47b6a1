"""The bench's memory of its own frames (udp_multicast loops them back): an identical frame sent
twice within the memory, whose first echo came, neither crashes the loop when the older send
is forgotten nor makes the second echo look like another sender's."""

from __future__ import annotations

from types import SimpleNamespace

import can

from hil.runner.loop import REMEMBER_SENT, ClosedLoop, _Run


def _bench() -> SimpleNamespace:
    run = _Run.__new__(_Run)
    run.sent_frames, run.sent_window = {}, {}
    run.sent_order = __import__("collections").deque()
    return SimpleNamespace(_run=run)


def test_a_frame_sent_twice_in_the_memory_keeps_its_second_echo():
    bench = _bench()
    same = can.Message(arbitration_id=0x100, data=b"\x55\x12\x00\x61\x04\x00\x00\xad")
    ClosedLoop._remember(bench, same)
    assert ClosedLoop._own_echo(bench, same)  # its echo came
    for k in range(REMEMBER_SENT - 1):
        ClosedLoop._remember(bench, can.Message(arbitration_id=0x100,
                                                data=k.to_bytes(8, "little")))
    ClosedLoop._remember(bench, same)  # the same bytes again (the counter wrapped)
    # The older send of it leaves the memory here (it raised KeyError once).
    ClosedLoop._remember(bench, can.Message(arbitration_id=0x100, data=b"\xff" * 8))
    assert ClosedLoop._own_echo(bench, same)  # the second send's echo is still the bench's
    assert not ClosedLoop._own_echo(bench, same)  # and only one copy of it
