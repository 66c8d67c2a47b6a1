"""The stub's watchdog and the bench's reply wait (issue 13): a watchdog close is no reply.

A controller that has accepted LoadCell *k* and then fails to answer it sends, one watchdog
period later, a ValveCmd with Mode WATCHDOG echoing *k* (the last accepted counter, as the DBC
says). In ``--fast`` the bench waits :data:`~hil.runner.loop.LoopOptions.reply_timeout_s`
(0.5 s) for the reply to *k*: as long as the documented watchdog (:data:`hil.protocol.WATCHDOG_S`).
When the watchdog frame comes inside that wait, today's loop takes it as the reply: the
controller looks alive, every frame "answered" 0.45-0.5 s late with both valves closed, and the
verdict blames latency (or, when the race goes the other way, a clear error): same inputs,
different verdicts.

The loop-side fix (hil/runner/loop.py, not this branch's file) is either of: never take a Mode
WATCHDOG ValveCmd as the reply to a pending frame (apply it as the close it is, count it), or
wait for a reply for less than the watchdog (e.g. WATCHDOG_S / 2). This test holds for both.
"""

from __future__ import annotations

import uuid

import can
import pytest

from firmware_stub.node import ControllerNode
from hil.protocol import WATCHDOG_S, ValveCmd, ValveMode, load_codec
from hil.runner.loop import LoopOptions
from hil.runner.run import RunOptions, run_bench

CODEC = load_codec()
VALVE_CMD_ID = CODEC.frame_id(ValveCmd)
ANSWERS = 20  # the controller answers this many LoadCells, then only its watchdog speaks
# A watchdog a little inside the bench's wait makes today's race certain; a real controller's
# timer is that coarse (the stub's loop alone polls every 50 ms).
CONTROLLER_WATCHDOG_S = 0.45


class _StopsAnswering:
    """The stub's bus, minus its regular ValveCmds after the first ``ANSWERS``: a controller
    whose command path hangs while its watchdog timer still runs."""

    def __init__(self, bus: can.BusABC):
        self.bus = bus
        self.channel_info = bus.channel_info
        self.answered = 0

    def recv(self, timeout=None):
        return self.bus.recv(timeout)

    def send(self, msg: can.Message, timeout=None) -> None:
        if msg.arbitration_id == VALVE_CMD_ID and CODEC.decode(msg).mode is not ValveMode.WATCHDOG:
            self.answered += 1
            if self.answered > ANSWERS:
                return
        self.bus.send(msg, timeout)


def test_the_case_is_the_documented_one():
    assert LoopOptions().reply_timeout_s >= WATCHDOG_S > CONTROLLER_WATCHDOG_S


@pytest.mark.xfail(strict=True, reason="issue 13: in --fast a Mode WATCHDOG ValveCmd that comes "
                   "within the reply wait (0.5 s = the documented watchdog) is taken as the "
                   "reply; the fix is in hil/runner/loop.py (never take WATCHDOG as a reply, or "
                   "wait less than WATCHDOG_S)")
def test_a_watchdog_close_is_never_taken_as_the_reply():
    channel = f"hil-wd-{uuid.uuid4().hex[:8]}"
    stub_bus = can.Bus(interface="virtual", channel=channel)
    node = ControllerNode(_StopsAnswering(stub_bus), controller="kf",
                          watchdog_s=CONTROLLER_WATCHDOG_S).start()
    try:
        result = run_bench(RunOptions(controller="external", bus=f"virtual:{channel}",
                                      duration_s=4.0))
    finally:
        node.stop()
        stub_bus.shutdown()
    assert node.stats().watchdog_trips >= 1  # the controller's watchdog did speak
    # Every frame after the 20th went unanswered: missed, and the controller reported stopped.
    assert result.check("timing.missed_replies").value >= 10, result.summary()
    assert result.check("controller.failures").value >= 1, result.summary()
