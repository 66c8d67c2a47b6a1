"""Frames to the controller and its answers back: the paper's LCM playback, over CAN.

:class:`HilLink` is the bench's end of a bus with the controller under test on it (the firmware
stub, or a board already there). :meth:`HilLink.play` sends the bench's frames (LoadCell and
Setpoint: from a recorded log read with python-can's ``LogReader``, or made up by a test) and
collects every ValveCmd:

- **fast**: lock-step, as the bench's fast clock does: each LoadCell waits for the ValveCmd that
  echoes its counter (the reply contract), so a replay takes as long as the round trips;
- **realtime**: paced by the frames' own timestamps through python-can's ``MessageSync``, with
  the replies collected as they come by a ``Notifier``.

A LoadCell's counter is read through the codec (the mapping's ``counter`` role, wherever the DBC
puts it), never from a fixed byte, and a reply is paired by the mapping's reply contract:
``echo`` by the counter the ValveCmd echoes, ``any`` (a LoadCell without a counter) with the
latest frame still waiting, as the loop pairs them (:mod:`hil.runner.pairing`). Under ``event``
no command answers a frame: every one is counted in ``unmatched_replies``.

The answer is a :class:`Playback`: numpy arrays, one row per LoadCell sent.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import can
import numpy as np

from hil.protocol import Codec, ControllerStatus, FrameError, LoadCell, ValveCmd, ValveMode
from hil.runner.controller import ControllerUnderTest
from hil.runner.loop import REPLY_TIMEOUT_S


@dataclass
class Playback:
    """What the controller answered to each LoadCell frame played to it.

    Per LoadCell (arrays of one length): ``t_s`` (the frame's timestamp), ``counter`` (as the
    codec reads it; -1 where the frame has none), ``force_lbf`` (what was sent), ``answered``,
    ``fill``, ``vent``, ``estimate_lbf`` (NaN where unanswered), ``latency_s`` (sent to
    answered, wall clock; NaN where unanswered).
    """

    t_s: np.ndarray
    counter: np.ndarray
    force_lbf: np.ndarray
    answered: np.ndarray
    fill: np.ndarray
    vent: np.ndarray
    estimate_lbf: np.ndarray
    latency_s: np.ndarray
    #: ValveCmd frames that echoed no LoadCell still waiting (late, or a wrong counter).
    unmatched_replies: int = 0
    #: Watchdog closes (Mode WATCHDOG), which echo the last counter on purpose.
    watchdog_replies: int = 0
    heartbeats: int = 0
    #: Received frames that did not decode: kind -> count.
    rejected: dict[str, int] = field(default_factory=dict)

    @property
    def frames(self) -> int:
        return int(self.t_s.size)

    @property
    def missed(self) -> int:
        """LoadCell frames that got no ValveCmd echoing their counter."""
        return int(np.count_nonzero(~self.answered))

    @property
    def interlock_violations(self) -> int:
        """Answers that opened fill and vent together."""
        return int(np.count_nonzero(self.fill & self.vent))


class HilLink:
    """The bench's end of the bus, with the controller under test on it.

    Attributes:
        bus: the open python-can bus (the bench's node).
        codec: the DBC codec.
        spec: the bus actually used (``virtual:<channel>``, ``slcan:/dev/pts/3``, ...).
        controller: the controller under test (:meth:`~ControllerUnderTest.gone` says if it died).
        kind: ``ma``, ``kf`` or ``external``.
        fast: lock-step (True) or paced by timestamps (False).
    """

    def __init__(
        self, bus: can.BusABC, codec: Codec, spec: str, controller: ControllerUnderTest,
        kind: str, *, fast: bool, on_close: Callable[[], object] | None = None,
    ):
        self.bus = bus
        self.codec = codec
        self.spec = spec
        self.controller = controller
        self.kind = kind
        self.fast = fast
        self._ids = {codec.frame_id(ValveCmd): ValveCmd,
                     codec.frame_id(ControllerStatus): ControllerStatus}
        self._loadcell_id = codec.frame_id(LoadCell)
        self._contract = codec.reply_contract
        self._on_close = on_close
        self._closed = False

    def __enter__(self) -> HilLink:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    @property
    def description(self) -> str:
        return self.controller.description

    def close(self) -> None:
        """Stop the stub (if the bench started it), shut the bus down and release the interface;
        safe to call twice."""
        if self._closed:
            return
        self._closed = True
        with contextlib.suppress(Exception):
            self.controller.stop()
        with contextlib.suppress(Exception):
            self.bus.shutdown()
        if self._on_close is not None:
            self._on_close()

    def play(
        self, messages: Iterable[can.Message], *, reply_timeout_s: float = REPLY_TIMEOUT_S
    ) -> Playback:
        """Send ``messages`` to the controller (only the bench's and the mission's frames: the
        controller's own in a recorded log are left out) and collect its answers.

        Args:
            messages: frames with timestamps in seconds (any origin: the first sets t = 0).
            reply_timeout_s: fast: how long each LoadCell waits for its answer; both clocks:
                how long the end of the playback waits for the last answers.
        """
        bench = [m for m in messages if m.arbitration_id not in self._ids]
        loadcells = [m for m in bench if m.arbitration_id == self._loadcell_id]
        n = len(loadcells)
        self._rows = {
            "t_s": np.array([m.timestamp for m in loadcells], dtype=float),
            "counter": np.zeros(n, dtype=int),
            "force_lbf": np.full(n, math.nan),
            "answered": np.zeros(n, dtype=bool),
            "fill": np.zeros(n, dtype=bool),
            "vent": np.zeros(n, dtype=bool),
            "estimate_lbf": np.full(n, math.nan),
            "latency_s": np.full(n, math.nan),
        }
        if n:
            self._rows["t_s"] -= bench[0].timestamp
        # key -> (row, sent wall time), oldest first; the key is the counter under ``echo``,
        # the row otherwise.
        self._waiting: dict[int, tuple[int, float]] = {}
        self._stats = {"unmatched": 0, "watchdog": 0, "heartbeats": 0}
        self._rejected: dict[str, int] = {}
        self._lock = threading.Lock()
        if self.fast:
            self._play_lockstep(bench, reply_timeout_s)
        else:
            self._play_paced(bench, reply_timeout_s)
        return Playback(**self._rows, unmatched_replies=self._stats["unmatched"],
                        watchdog_replies=self._stats["watchdog"],
                        heartbeats=self._stats["heartbeats"], rejected=dict(self._rejected))

    # -- the two clocks --------------------------------------------------------------------

    def _play_lockstep(self, bench: list[can.Message], timeout_s: float) -> None:
        row = 0
        for msg in bench:
            key = self._send(msg, row)
            if msg.arbitration_id != self._loadcell_id:
                continue
            deadline = time.perf_counter() + timeout_s
            while key in self._waiting and (left := deadline - time.perf_counter()) > 0:
                reply = self.bus.recv(timeout=left)
                if reply is not None:
                    self._on_reply(reply)
            with self._lock:
                self._waiting.pop(key, None)  # missed: a later echo is no longer its own
            while (extra := self.bus.recv(timeout=0.0)) is not None:
                self._on_reply(extra)
            row += 1

    def _play_paced(self, bench: list[can.Message], timeout_s: float) -> None:
        listener = _Collect(self._on_reply)
        notifier = can.Notifier(self.bus, [listener], timeout=0.01)
        try:
            row = 0
            for msg in can.MessageSync(bench, timestamps=True, skip=3600.0):
                self._send(msg, row)
                if msg.arbitration_id == self._loadcell_id:
                    row += 1
            deadline = time.perf_counter() + timeout_s
            while self._waiting and time.perf_counter() < deadline:
                time.sleep(0.005)
        finally:
            notifier.stop()

    # -- frames ----------------------------------------------------------------------------

    def _send(self, msg: can.Message, row: int) -> int | None:
        """Send ``msg``; for a LoadCell, the key its reply is awaited under."""
        out = can.Message(arbitration_id=msg.arbitration_id, data=bytes(msg.data),
                          is_extended_id=msg.is_extended_id, dlc=msg.dlc)
        key = None
        if msg.arbitration_id == self._loadcell_id:
            rows = self._rows
            counter = None
            try:
                frame = self.codec.decode(out)
            except FrameError:
                # A frame played broken on purpose (a bad CRC, out of range) still carries its
                # counter where the DBC puts it; the controller may answer it or not.
                counter = self.codec.wire_counter(out)
            else:
                rows["force_lbf"][row] = frame.force_lbf
                counter = frame.counter
            rows["counter"][row] = -1 if counter is None else counter
            key = {"echo": counter, "any": row}.get(self._contract)  # event: none awaited
            if key is not None:
                with self._lock:
                    if self._contract == "any":
                        # As in hil.runner.pairing: a command answers the newest LoadCell; one
                        # a newer frame has followed unanswered is missed, and a second command
                        # in the same period answers nothing (unmatched).
                        self._waiting.clear()
                    self._waiting[key] = (row, time.perf_counter())
        self.bus.send(out)
        return key

    def _on_reply(self, msg: can.Message) -> None:
        wall = time.perf_counter()
        kind = self._ids.get(msg.arbitration_id)
        if kind is None or msg.is_error_frame:
            return  # our own frames looped back, other nodes' traffic
        try:
            frame = self.codec.decode(msg)
        except FrameError as error:
            self._rejected[error.kind] = self._rejected.get(error.kind, 0) + 1
            return
        if isinstance(frame, ControllerStatus):
            self._stats["heartbeats"] += 1
            return
        if frame.mode is ValveMode.WATCHDOG:
            self._stats["watchdog"] += 1
            return
        with self._lock:
            if self._contract == "echo":
                waiting = self._waiting.pop(frame.echo_counter, None)
            elif self._contract == "any" and self._waiting:
                _key, waiting = self._waiting.popitem()
            else:
                waiting = None
        if waiting is None:
            self._stats["unmatched"] += 1
            return
        row, sent = waiting
        rows = self._rows
        rows["answered"][row] = True
        rows["fill"][row] = frame.fill
        rows["vent"][row] = frame.vent
        rows["estimate_lbf"][row] = frame.estimate_lbf
        rows["latency_s"][row] = wall - sent


class _Collect(can.Listener):
    def __init__(self, callback):
        self._callback = callback

    def on_message_received(self, msg: can.Message) -> None:
        self._callback(msg)
