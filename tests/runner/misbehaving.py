"""Controllers built to break the bench's checks: real CAN nodes on a virtual bus, speaking the
DBC, each wrong in one way. The firmware stub is the one that behaves."""

from __future__ import annotations

import threading
import time

import can

from hil.protocol import (
    ControllerState,
    ControllerStatus,
    LoadCell,
    ValveCmd,
    ValveMode,
    load_codec,
)


class MisbehavingNode:
    """Answers LoadCell frames through :meth:`answer`, which subclasses make wrong."""

    #: Sends a ControllerStatus before every 10th answer (a node that is not the controller
    #: does not).
    heartbeats = True

    def __init__(self, channel: str, codec=None):
        self.codec = codec or load_codec()
        self.bus = can.Bus(interface="virtual", channel=channel)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._main, daemon=True)
        self.frames = 0

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join(timeout=5)
        self.bus.shutdown()

    def _main(self) -> None:
        loadcell_id = self.codec.frame_id(LoadCell)
        while not self._stop.is_set():
            msg = self.bus.recv(timeout=0.05)
            if msg is None or msg.arbitration_id != loadcell_id:
                continue
            frame = self.codec.decode(msg)
            if self.heartbeats and self.frames % 10 == 0:
                self.send(ControllerStatus(ControllerState.RUN, counter=self.frames & 0xFF))
            for reply in self.answer(frame):
                self.send(reply)
            self.frames += 1

    def send(self, frame) -> None:
        self.bus.send(self.codec.encode(frame))

    def answer(self, frame: LoadCell) -> list:
        return [ValveCmd(False, False, ValveMode.REGULATE, frame.counter, frame.force_lbf)]


class Chatterer(MisbehavingNode):
    """Opens a valve on every other frame, whatever the force."""

    def answer(self, frame):
        fill = self.frames % 4 == 0
        vent = self.frames % 4 == 2
        return [ValveCmd(fill, vent, ValveMode.REGULATE, frame.counter, frame.force_lbf)]


class BothOpen(MisbehavingNode):
    """Opens fill and vent together now and then: the interlock the bench must catch."""

    def answer(self, frame):
        both = self.frames % 50 == 25
        return [ValveCmd(both, both, ValveMode.REGULATE, frame.counter, frame.force_lbf)]


class GoesSilent(MisbehavingNode):
    """Answers properly, then stops answering (a hung controller)."""

    def __init__(self, channel: str, after: int):
        super().__init__(channel)
        self.after = after

    def answer(self, frame):
        return [] if self.frames >= self.after else super().answer(frame)


class AnswersLate(MisbehavingNode):
    """Answers every frame, but only after ``delay_s`` of wall clock."""

    def __init__(self, channel: str, delay_s: float):
        super().__init__(channel)
        self.delay_s = delay_s

    def answer(self, frame):
        time.sleep(self.delay_s)
        return super().answer(frame)


class WrongCounter(MisbehavingNode):
    """Answers every frame, echoing the wrong counter (breaks the reply contract)."""

    def answer(self, frame):
        return [ValveCmd(False, False, ValveMode.REGULATE, (frame.counter + 7) & 0xFF, 0.0)]


class Garbage(MisbehavingNode):
    """Answers properly, and sprays malformed frames onto the bus besides."""

    def answer(self, frame):
        good = super().answer(frame)[0]
        if self.frames % 20 == 5:
            msg = self.codec.encode(good)
            bad_crc = bytearray(msg.data)
            bad_crc[7] ^= 0xFF
            self.bus.send(can.Message(arbitration_id=msg.arbitration_id, data=bad_crc,
                                      is_extended_id=False))
            self.bus.send(can.Message(arbitration_id=msg.arbitration_id, data=bad_crc[:5],
                                      is_extended_id=False))
            self.bus.send(can.Message(arbitration_id=0x3F1, data=b"\x01\x02",
                                      is_extended_id=False))
        return [good]


class BadCrcReplies(MisbehavingNode):
    """Answers every frame, but with byte 7 (the CRC) wrong: every reply is rejected."""

    def answer(self, frame):
        msg = self.codec.encode(super().answer(frame)[0])
        data = bytearray(msg.data)
        data[7] ^= 0xFF
        self.bus.send(can.Message(arbitration_id=msg.arbitration_id, data=data,
                                  is_extended_id=False))
        return []


class ExtendedIdReplies(MisbehavingNode):
    """Answers every frame, on the ValveCmd's ID as a 29-bit extended ID: every reply is
    rejected."""

    def answer(self, frame):
        msg = self.codec.encode(super().answer(frame)[0])
        self.bus.send(can.Message(arbitration_id=msg.arbitration_id, data=msg.data,
                                  is_extended_id=True))
        return []


class WatchdogFiller(MisbehavingNode):
    """A third node, not the controller: after every ``every``-th LoadCell it sends a ValveCmd
    with Fill=1 and Mode WATCHDOG echoing that frame's counter (the attack of issue 13). No
    heartbeats: the controller under test sends those."""

    heartbeats = False

    def __init__(self, channel: str, every: int = 10):
        super().__init__(channel)
        self.every = every
        self.sent = 0

    def answer(self, frame):
        if self.frames % self.every:
            return []
        self.sent += 1
        return [ValveCmd(True, False, ValveMode.WATCHDOG, frame.counter, 0.0)]


class SecondLoadCell(MisbehavingNode):
    """A second LoadCell sender on the bench's ID: one frame after each of the bench's, with
    counter + 128, or always ``counter``; ``first``: one frame before the bench sends any."""

    heartbeats = False

    def __init__(self, channel: str, *, counter: int | None = None, first: bool = False):
        super().__init__(channel)
        self.counter = counter
        self.first = first
        self.sent = 0

    def __enter__(self):
        if self.first:
            self.send(LoadCell(30.0, self.counter or 0, False, False, False))
            self.sent += 1
        return super().__enter__()

    def answer(self, frame):
        self.sent += 1
        counter = (frame.counter + 128) & 0xFF if self.counter is None else self.counter
        return [LoadCell(frame.force_lbf + 5.0, counter, False, False, False)]


class IgnoresWatchdog(MisbehavingNode):
    """Keeps the fill valve open on every frame and has no watchdog: when LoadCell frames stop,
    the valve stays open (the fail-safe the bench must catch)."""

    def answer(self, frame):
        return [ValveCmd(True, False, ValveMode.REGULATE, frame.counter, frame.force_lbf)]


class Credulous(MisbehavingNode):
    """Answers every frame on the LoadCell ID, echoing byte 3 (the counter), whatever its CRC,
    length or sequence: it answers duplicates, stale, skipped and corrupted frames."""

    def _main(self) -> None:
        loadcell_id = self.codec.frame_id(LoadCell)
        while not self._stop.is_set():
            msg = self.bus.recv(timeout=0.05)
            if msg is None or msg.arbitration_id != loadcell_id or len(msg.data) < 4:
                continue
            if self.frames % 10 == 0:
                self.send(ControllerStatus(ControllerState.RUN, counter=self.frames & 0xFF))
            self.send(ValveCmd(False, False, ValveMode.REGULATE, msg.data[3], 0.0))
            self.frames += 1
