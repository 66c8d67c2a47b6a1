"""The firmware stub as a CAN node: LoadCell in, ValveCmd out, heartbeat, watchdog, rejections.

:class:`ControllerLogic` is the node's behaviour with no I/O (messages and the time in, messages
out); :class:`ControllerNode` runs it over a ``can.BusABC`` on a thread or in the foreground.

The contract the bench relies on (``docs/protocol.md`` has the whole of it):

- exactly one ValveCmd per *accepted* LoadCell, echoing its counter, sent at once;
- the estimators step by the nominal LoadCell cycle of the DBC, never by the wall clock, so a
  bench that runs simulated time in lock-step sees what a real-time bench would;
- the first LoadCell accepted after start or after a watchdog trip, and every 10th accepted
  after it (1 Hz in sample time), is preceded by a ControllerStatus, and while no LoadCell
  arrives a ControllerStatus goes out every 1 s of wall clock. Counting from the first matters:
  the idle heartbeat stops when LoadCell frames start, so a heartbeat on the 10th frame only left
  up to 1.0 + 0.9 s without one, over a watcher's 1.5 s limit;
- watchdog: no valid LoadCell for 0.5 s of wall clock after the first one -> one ValveCmd with
  both valves closed and Mode WATCHDOG (EchoCounter = the last accepted), State WATCHDOG and the
  WatchdogTripped bit; the next LoadCell, whatever its counter, recovers;
- a frame with a bad CRC, a wrong length, an out-of-range value, a stale or skipped counter
  (the node then resynchronises on it, so the next consecutive frame is accepted) or an unknown
  ID is counted and not answered; ValveCmd and ControllerStatus frames (a controller's own
  traffic, which udp_multicast loops back) are ignored.

The stub knows the DBC and nothing else of ``hil``: it imports only :mod:`hil.protocol`,
:mod:`hil.errors` and python-can here, never the plant or the sensor models.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Self

import can

from firmware_stub.controllers import (
    DEFAULT_FILL_RATE_LBF_PER_S,
    DEFAULT_VENT_RATE_LBF_PER_S,
    PAPER_Q_LBF2,
    PAPER_R_LBF2,
    Estimator,
    make_estimator,
    valve_command,
)
from hil.bus.health import ErrorStreak
from hil.bus.lockstep import answer_frame, run_timers
from hil.errors import BusError
from hil.protocol import (
    HEARTBEAT_S,
    WATCHDOG_S,
    Codec,
    ControllerState,
    ControllerStatus,
    FrameError,
    LoadCell,
    Setpoint,
    SetpointMode,
    ValveCmd,
    ValveMode,
    load_codec,
)

log = logging.getLogger(__name__)

#: The deadband a stub holds until a Setpoint frame brings one.
DEFAULT_DEADBAND_LBF = 1.25
STATUS_EVERY = 10  # accepted LoadCell frames per heartbeat: 1 Hz at the 10 Hz LoadCell cycle
_SATURATE = 255


@dataclass(frozen=True, slots=True)
class NodeStats:
    """What the node has done since start (full counts; ControllerStatus saturates at 255)."""

    received: int = 0  # every frame handed to the logic
    accepted: int = 0
    replies: int = 0
    heartbeats: int = 0
    setpoints: int = 0
    ignored: int = 0
    watchdog_trips: int = 0
    rejected_crc: int = 0
    rejected_length: int = 0
    rejected_counter: int = 0
    rejected_unknown: int = 0
    rejected_range: int = 0
    internal_errors: int = 0
    send_errors: int = 0
    recv_errors: int = 0

    @property
    def rejected(self) -> int:
        return (
            self.rejected_crc
            + self.rejected_length
            + self.rejected_counter
            + self.rejected_unknown
            + self.rejected_range
        )


_REJECT_FIELD = {
    "crc": "rejected_crc",
    "length": "rejected_length",
    "unknown_id": "rejected_unknown",
    "range": "rejected_range",
    "counter": "rejected_counter",  # an own E2E counter out of sequence (Codec.endpoint)
}


class ControllerLogic:
    """The node's state machine. Not thread-safe by itself: :class:`ControllerNode` locks it.

    Args:
        estimator: a :class:`~firmware_stub.controllers.MovingAverageEstimator` or
            :class:`~firmware_stub.controllers.KalmanEstimator`.
        deadband_lbf: the deadband until a Setpoint frame brings one.
        setpoint_lbf: the setpoint until a Setpoint frame brings one; None means HOLD (both
            valves closed) until then.
        codec: the protocol codec (default: the repository's DBC).
        watchdog_s: wall-clock silence after which the valves close.
        heartbeat_s: wall-clock interval of ControllerStatus while no LoadCell arrives.
        now: the wall-clock time at start (for the first idle heartbeat).
    """

    def __init__(
        self,
        estimator: Estimator,
        *,
        deadband_lbf: float,
        setpoint_lbf: float | None = None,
        codec: Codec | None = None,
        watchdog_s: float = WATCHDOG_S,
        heartbeat_s: float = HEARTBEAT_S,
        now: float = 0.0,
        status_every: int = STATUS_EVERY,
    ):
        if not deadband_lbf >= 0:
            raise ValueError(f"deadband must be >= 0 lbf, got {deadband_lbf}")
        # This node's own end of the bus: its E2E transmit counters and receive state are its
        # own, not those of another node that shares the (cached) codec in this process.
        self.codec = (codec or load_codec()).endpoint()
        self.estimator = estimator
        self.deadband_lbf = float(deadband_lbf)
        self.setpoint_lbf = 0.0 if setpoint_lbf is None else float(setpoint_lbf)
        self.mode = SetpointMode.HOLD if setpoint_lbf is None else SetpointMode.REGULATE
        self.setpoint_missing = True
        self.watchdog_s = watchdog_s
        self.heartbeat_s = heartbeat_s
        self.status_every = max(1, int(status_every))

        codec = self.codec
        # Frames are told by (ID, extended), as the mapping's DBC gives them.
        ignored = {codec.frame_key(ValveCmd)}
        self._has_status = codec.has(ControllerStatus)
        if self._has_status:
            ignored.add(codec.frame_key(ControllerStatus))
        else:  # nothing to send: the idle heartbeat never comes due
            self.heartbeat_s = math.inf
        self._ignored_keys = frozenset(ignored)
        self._estimate_range = (
            codec.field_range(ValveCmd, "estimate_lbf") if codec.has(ValveCmd, "estimate_lbf")
            else (-math.inf, math.inf))
        self._counter_modulus = codec.counter_modulus(LoadCell)
        self._status_modulus = (
            codec.counter_modulus(ControllerStatus) if self._has_status else 1)
        #: "event": send a ValveCmd only when the command changes (no reply per LoadCell).
        self._event_driven = codec.reply_contract == "event"
        self._last_sent: tuple | None = None

        self._counts = dict.fromkeys(NodeStats.__dataclass_fields__, 0)
        self._last_counter: int | None = None  # for the sequence check (resyncs on rejects)
        self._last_accepted_counter = 0  # what a watchdog ValveCmd echoes
        self._resync = True  # accept any counter: at start and after a watchdog trip
        self._valves = (False, False)  # the command in force since the last ValveCmd
        self._sensor_fault = False
        self._watchdog_tripped = False
        self._last_loadcell_at: float | None = None
        self._last_status_at = now
        self._status_counter = 0
        self._run_accepted = 0  # LoadCells accepted since start or the last watchdog trip

    # --- inputs --------------------------------------------------------------------------

    def on_message(self, msg: can.Message, now: float) -> list[can.Message]:
        """Handle one received frame; return the frames to send, in order."""
        self._counts["received"] += 1
        if (msg.arbitration_id, msg.is_extended_id) in self._ignored_keys:
            self._counts["ignored"] += 1
            return []
        try:
            frame = self.codec.decode(msg)
        except FrameError as error:
            self._counts[_REJECT_FIELD[error.kind]] += 1
            log.debug("rejected: %s", error)
            return []
        if type(frame) is LoadCell:
            return self._on_loadcell(frame, now)
        if type(frame) is Setpoint:
            self._on_setpoint(frame)
        return []

    def on_tick(self, now: float) -> list[can.Message]:
        """Run the timers (watchdog, idle heartbeat); return the frames to send."""
        out: list[can.Message] = []
        if (
            self._last_loadcell_at is not None
            and not self._watchdog_tripped
            and now - self._last_loadcell_at >= self.watchdog_s
        ):
            self._trip_watchdog(now, out)
        idle_since = self._last_status_at
        if self._last_loadcell_at is not None and self._last_loadcell_at > idle_since:
            idle_since = self._last_loadcell_at
        if now - idle_since >= self.heartbeat_s and self._has_status:
            out.append(self._status(now))
        return out

    def next_deadline(self) -> float:
        """The wall-clock time at which :meth:`on_tick` next has something to do."""
        last = self._last_loadcell_at
        deadline = max(self._last_status_at, last if last is not None else -math.inf)
        deadline += self.heartbeat_s
        if last is not None and not self._watchdog_tripped:
            deadline = min(deadline, last + self.watchdog_s)
        return deadline

    def stats(self) -> NodeStats:
        return NodeStats(**self._counts)

    def count(self, field: str) -> None:
        """Add one to a :class:`NodeStats` counter (for the node's own I/O errors)."""
        self._counts[field] += 1

    @property
    def state(self) -> ControllerState:
        if self._watchdog_tripped:
            return ControllerState.WATCHDOG
        if self._counts["accepted"] == 0:
            return ControllerState.INIT
        if self._sensor_fault:
            return ControllerState.FAULT
        return ControllerState.RUN

    # --- behaviour -----------------------------------------------------------------------

    def _on_loadcell(self, frame: LoadCell, now: float) -> list[can.Message]:
        counts = self._counts
        if (not self._resync and frame.counter is not None
                and frame.counter != (self._last_counter + 1) % self._counter_modulus):
            counts["rejected_counter"] += 1
            log.debug("rejected: LoadCell counter %d after %d", frame.counter, self._last_counter)
            self._last_counter = frame.counter  # resync: the next consecutive frame is accepted
            return []
        if self._resync:  # the first of a run: the idle heartbeat has just stopped
            self._run_accepted = 0
        self._resync = False
        self._last_counter = self._last_accepted_counter = frame.counter
        self._last_loadcell_at = now
        if self._watchdog_tripped:
            self._watchdog_tripped = False
            log.info("watchdog: LoadCell frames are back (counter %s)", frame.counter)
        counts["accepted"] += 1

        fault = frame.sensor_fault
        z = None if fault else frame.force_lbf
        estimate = self.estimator.update(z, *self._valves)  # the command of the interval ending
        if fault:
            fill, vent, mode = False, False, ValveMode.FAULT
        elif self.mode is SetpointMode.HOLD:
            fill, vent, mode = False, False, ValveMode.HOLD
        else:
            fill, vent = valve_command(self.estimator, self.setpoint_lbf, self.deadband_lbf)
            mode = ValveMode.REGULATE
        self._sensor_fault = fault
        self._valves = (fill, vent)

        out = []
        if self._run_accepted % self.status_every == 0 and self._has_status:
            out.append(self._status(now))
        self._run_accepted += 1
        if self._event_driven and self._last_sent == (fill, vent, mode):
            return out
        out.append(self._valve_cmd(fill, vent, mode, frame.counter, estimate))
        return out

    def _on_setpoint(self, frame: Setpoint) -> None:
        self.setpoint_lbf = frame.setpoint_lbf
        if frame.deadband_lbf is not None:  # a mapping without one: the configured deadband
            self.deadband_lbf = frame.deadband_lbf
        self.mode = frame.mode
        self.setpoint_missing = False
        self._counts["setpoints"] += 1

    def _trip_watchdog(self, now: float, out: list[can.Message]) -> None:
        self._watchdog_tripped = True
        self._resync = True
        self._valves = (False, False)
        self._counts["watchdog_trips"] += 1
        self.codec.resync()  # E2E counters too: whatever comes back after the silence is new
        log.warning(
            "watchdog: no valid LoadCell for %.3f s, valves closed",
            now - self._last_loadcell_at,
        )
        if self._has_status:
            out.append(self._status(now))
        echo, estimate = self._last_accepted_counter, self.estimator.estimate
        out.append(self._valve_cmd(False, False, ValveMode.WATCHDOG, echo, estimate))
        # Frames that come back after a silence start a new mission: the estimate of the old one
        # (the force at its end, a half-full moving-average window) would only mislead it.
        self.estimator.reset()

    def _valve_cmd(
        self, fill: bool, vent: bool, mode: ValveMode, echo: int, estimate: float
    ) -> can.Message:
        low, high = self._estimate_range
        if math.isnan(estimate):  # no usable sample yet
            estimate = 0.0
        estimate = low if estimate < low else high if estimate > high else estimate
        self._counts["replies"] += 1
        self._last_sent = (fill, vent, mode)
        return self.codec.encode(
            ValveCmd(fill=fill, vent=vent, mode=mode, echo_counter=echo, estimate_lbf=estimate)
        )

    def _status(self, now: float) -> can.Message:
        c = self._counts
        frame = ControllerStatus(
            state=self.state,
            watchdog_tripped=self._watchdog_tripped,
            setpoint_missing=self.setpoint_missing,
            sensor_fault=self._sensor_fault,
            rejected_crc=min(c["rejected_crc"], _SATURATE),
            rejected_length=min(c["rejected_length"], _SATURATE),
            rejected_counter=min(c["rejected_counter"], _SATURATE),
            rejected_unknown=min(c["rejected_unknown"], _SATURATE),
            rejected_range=min(c["rejected_range"], _SATURATE),
            counter=self._status_counter,
        )
        self._status_counter = (self._status_counter + 1) % self._status_modulus
        self._last_status_at = now
        c["heartbeats"] += 1
        return self.codec.encode(frame)


#: Receive errors in a row after which the node waits 10 ms before it tries again.
_BACKOFF_AFTER_ERRORS = 3


class ControllerNode:
    """The stub controller on a bus: :meth:`start` on a thread, or :meth:`run` in the foreground.

    Args:
        bus: any ``can.BusABC``; the node does not shut it down (its owner does).
        controller: ``"ma"`` (moving average + bang-bang) or ``"kf"`` (Kalman + bang-bang).
        deadband_lbf: the deadband until a Setpoint frame arrives.
        setpoint_lbf: the setpoint until a Setpoint frame arrives (None: HOLD until then).
        ma_window: N of the moving average.
        kf_q, kf_r: the Kalman filter's process and measurement noise, lbf^2.
        kf_fill_rate_lbf_per_s, kf_vent_rate_lbf_per_s: the Kalman model's valve rates.
        watchdog_s: wall-clock silence after which the valves close.
        heartbeat_s: ControllerStatus interval while no LoadCell arrives.
        codec: the protocol codec (default: the repository's DBC).
        clock: the wall clock (``time.monotonic``).
        max_recv_errors: consecutive receive errors after which the node stops with a BusError.
        sample_period_s: the LoadCell period the estimator steps by and the heartbeat counts in
            (default: the DBC's LoadCell cycle, 100 ms).
        poll_s: the longest wait in ``recv``: how soon :meth:`stop` takes effect.
    """

    def __init__(
        self,
        bus: can.BusABC,
        *,
        controller: str = "kf",
        deadband_lbf: float = DEFAULT_DEADBAND_LBF,
        setpoint_lbf: float | None = None,
        ma_window: int = 20,
        kf_q: float = PAPER_Q_LBF2,
        kf_r: float = PAPER_R_LBF2,
        kf_fill_rate_lbf_per_s: float = DEFAULT_FILL_RATE_LBF_PER_S,
        kf_vent_rate_lbf_per_s: float = DEFAULT_VENT_RATE_LBF_PER_S,
        watchdog_s: float = WATCHDOG_S,
        heartbeat_s: float = HEARTBEAT_S,
        codec: Codec | None = None,
        clock: Callable[[], float] = time.monotonic,
        max_recv_errors: int = 50,
        sample_period_s: float | None = None,
        poll_s: float = 0.05,
    ):
        self.bus = bus
        self.codec = codec or load_codec()
        self.controller = controller
        # The sample period the estimator steps by: the DBC's LoadCell cycle unless the bench
        # says its load cell runs at another rate.
        dt_s = sample_period_s or self.codec.cycle_time_s(LoadCell)
        estimator = make_estimator(
            controller,
            ma_window=ma_window,
            kf_q=kf_q,
            kf_r=kf_r,
            kf_fill_rate_lbf_per_s=kf_fill_rate_lbf_per_s,
            kf_vent_rate_lbf_per_s=kf_vent_rate_lbf_per_s,
            dt_s=dt_s,
        )
        self._clock = clock
        self.logic = ControllerLogic(
            estimator,
            deadband_lbf=deadband_lbf,
            setpoint_lbf=setpoint_lbf,
            codec=self.codec,
            watchdog_s=watchdog_s,
            heartbeat_s=heartbeat_s,
            now=clock(),
            status_every=round(1.0 / dt_s),  # 1 Hz in sample time
        )
        self.max_recv_errors = max_recv_errors
        self.error: BusError | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._poll_s = poll_s  # longest wait in recv, so stop() takes effect within it

    # --- lifecycle -----------------------------------------------------------------------

    def start(self) -> Self:
        """Run the node on a daemon thread. Idempotent."""
        if self._thread is None or not self._thread.is_alive():
            self._stop.clear()
            self._thread = threading.Thread(target=self._thread_main, name="firmware-stub")
            self._thread.daemon = True
            self._thread.start()
        return self

    def stop(self, timeout: float = 2.0) -> None:
        """Ask the loop to end and wait for the thread. Idempotent; safe in a signal handler."""
        self._stop.set()
        thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout)

    def is_running(self) -> bool:
        """True while the node's thread is serving the bus (a method, like Thread.is_alive)."""
        return self._thread is not None and self._thread.is_alive()

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *exc_info: object) -> None:
        self.stop()

    def stats(self) -> NodeStats:
        with self._lock:
            return self.logic.stats()

    # --- the loop ------------------------------------------------------------------------

    def run(self) -> None:
        """Serve the bus until :meth:`stop` (or a signal handler calling it).

        Raises:
            BusError: after ``max_recv_errors`` consecutive receive errors.
        """
        self._stop.clear()
        self._loop()
        if self.error is not None:
            raise self.error

    def _thread_main(self) -> None:
        self._loop()

    def _loop(self) -> None:
        bus, logic, clock, lock, stop = self.bus, self.logic, self._clock, self._lock, self._stop
        failures = 0
        streak = ErrorStreak(after_errors=_BACKOFF_AFTER_ERRORS)  # when to rest between tries
        while not stop.is_set():
            with lock:
                due, deadline = run_timers(logic, clock())
            for out in due:
                self._send(out)
            timeout = min(max(deadline - clock(), 0.0), self._poll_s)
            try:
                msg = bus.recv(timeout)
            except Exception as error:  # a backend may raise anything; never die silently
                failures += 1
                with lock:
                    logic.count("recv_errors")
                if failures >= self.max_recv_errors:
                    self.error = BusError(
                        f"firmware stub on {bus.channel_info}: {failures} receive errors in a "
                        f"row, stopping; the last: {error!r}"
                    )
                    log.error("%s", self.error)
                    return
                log.warning("receive error on %s (continuing): %r", bus.channel_info, error)
                streak.error(clock())
                if streak.spinning:
                    # Errors that keep coming are a failing transport: spare the CPU. A burst
                    # of bad datagrams (strays queued in the socket) is not: waiting after each
                    # put the stub 100 ms behind its LoadCells.
                    stop.wait(0.01)
                continue
            failures = 0
            streak.ok()
            if msg is None:
                continue
            with lock:
                replies = answer_frame(logic, msg, clock())
            for out in replies:
                self._send(out)

    def _send(self, msg: can.Message) -> None:
        try:
            self.bus.send(msg)
        except Exception as error:
            with self._lock:
                self.logic.count("send_errors")
            log.warning("send error on %s: %r", self.bus.channel_info, error)
