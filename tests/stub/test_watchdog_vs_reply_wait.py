"""The stub's watchdog and the bench's reply wait (issue 13): a watchdog close is no reply.

A controller that has accepted LoadCell *k* and then fails to answer it sends, one watchdog
period later, a ValveCmd with Mode WATCHDOG echoing *k* (the last accepted counter, as the DBC
says). In ``--fast`` the bench waited :data:`~hil.runner.loop.LoopOptions.reply_timeout_s`
(0.5 s) for the reply to *k*: as long as the documented watchdog (:data:`hil.protocol.WATCHDOG_S`).
When the watchdog frame came inside that wait, the loop on 99ed43f took it as the reply: the
controller looks alive, every frame "answered" 0.45-0.5 s late with both valves closed, and the
verdict blames latency (or, when the race goes the other way, a clear error): same inputs,
different verdicts.

The fix (hil/runner/loop.py, hil/runner/pairing.py) does both: a Mode WATCHDOG ValveCmd is
never taken as the reply to a pending frame (it is applied as the close it is, and counted), and
the fast reply wait defaults to WATCHDOG_S / 2. The test runs with both waits.
"""

from __future__ import annotations

import dataclasses
import uuid

import can
import pytest

from firmware_stub.node import ControllerNode
from hil.protocol import WATCHDOG_S, ValveCmd, ValveMode, load_codec
from hil.runner.loop import LoopOptions
from hil.runner.run import RunOptions, run_bench

#: Judged on the wall clock: make test's serial pass (docs/testing.md).
pytestmark = pytest.mark.wallclock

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


def test_the_reply_wait_is_below_the_watchdog():
    # A controller that got its LoadCell never trips its watchdog while the bench waits.
    assert LoopOptions().reply_timeout_s < CONTROLLER_WATCHDOG_S < WATCHDOG_S


@pytest.mark.parametrize("reply_timeout_s", [None, WATCHDOG_S])
def test_a_watchdog_close_is_never_taken_as_the_reply(reply_timeout_s):
    """With the default wait the watchdog cannot speak inside it; with a wait as long as the
    watchdog (the old default) it does, and its close is still no reply."""
    channel = f"hil-wd-{uuid.uuid4().hex[:8]}"
    stub_bus = can.Bus(interface="virtual", channel=channel)
    node = ControllerNode(_StopsAnswering(stub_bus), controller="kf",
                          watchdog_s=CONTROLLER_WATCHDOG_S).start()
    try:
        options = RunOptions(controller="external", bus=f"virtual:{channel}", duration_s=4.0)
        if reply_timeout_s is not None:
            options = dataclasses.replace(options, reply_timeout_s=reply_timeout_s)
        result = run_bench(options)
    finally:
        node.stop()
        stub_bus.shutdown()
    if reply_timeout_s is not None:
        assert node.stats().watchdog_trips >= 1  # the controller's watchdog did speak
        assert result.loop.watchdog_closes >= 1  # and the bench saw its close, as no reply
    # Every frame after the 20th went unanswered: missed, and the controller reported stopped.
    assert result.check("timing.missed_replies").value >= 10, result.summary()
    assert result.check("controller.failures").value >= 1, result.summary()
