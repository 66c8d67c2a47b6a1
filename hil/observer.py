"""What a bystander on the bus can know: a :class:`RunRecord` built from the frames alone.

:class:`BusObserver` is a python-can ``Listener``. Fed a live bus (``hil watch``) or a recorded
bus log (``hil check LOG``), it pairs every LoadCell with the ValveCmd echoing its counter, as the
bench does, and keeps the setpoint from Setpoint frames and the heartbeats from ControllerStatus.
A setpoint is in force only while its frames keep coming (no longer than
:data:`STALE_SETPOINT_CYCLES` of the DBC's cycle time without one) and ask to regulate (Mode
HOLD asks the controller to keep its valves closed): a LoadCell without one has a NaN setpoint,
judged for its reply but in no hold.
The bus carries the *measured* force and the controller's *estimate*, never the plant's true force
or its air: the checks that need those (:data:`NEEDS_PLANT`) cannot be judged from the bus, and
:func:`hil.recorded.judge_record` says so instead of guessing.

The LoadCell sender's jitter (each interval against the DBC's 100 ms period) stands in for the
bench's own schedule error: if the frames came late, the controller is not to blame (the verdict is
inconclusive). On a live bus the frames' own timestamps are used when they are the receiving
kernel's (SocketCAN, udp_multicast: the current wall clock), so this process's own scheduling
does not count against the sender; otherwise the time each frame reached this process.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from pathlib import Path

import can

from hil.bus.drops import DropCounter
from hil.bus.health import ErrorStreak
from hil.checks.builder import RecordBuilder
from hil.checks.record import RunRecord
from hil.checks.specs import SPECS
from hil.errors import ConfigError
from hil.protocol import (
    WATCHDOG_S,
    Codec,
    ControllerStatus,
    FrameError,
    LoadCell,
    Setpoint,
    SetpointMode,
    ValveCmd,
    load_codec,
)
from hil.protocol.contract import unjudged_checks
from hil.runner.loop import LoopOptions, Snapshot
from hil.runner.pairing import ReplyPairing
from hil.scenarios import Scenario
from hil.trace import TraceRow

#: Checks that need what only the bench knows (name → why), from their specs' ``needs_plant``.
_ONLY_THE_BENCH = "which is not on the bus (only the bench knows it)"
NEEDS_PLANT: dict[str, str] = {
    name: f"needs {spec.needs_plant}, {_ONLY_THE_BENCH}"
    for name, spec in SPECS.items() if spec.needs_plant
}

#: Out-of-sequence LoadCells that follow each other this many times in a row, with none of the
#: sequence judged so far between them, become the sequence judged (the old sender stopped).
RESYNC_AFTER = 3
#: Setpoint frames that stop for more than this many of their cycles (the DBC's cycle time) leave
#: the setpoint unknown: the mission may have moved on, and a hold kept from the last frame seen
#: would judge the controller against a setpoint nobody asked for any more.
STALE_SETPOINT_CYCLES = 3
#: How long the receive thread rests after each error once errors come in a row.
_ERROR_BACKOFF_S = 0.005


def needs_plant(name: str) -> str | None:
    """Why check ``name`` cannot be judged from the bus alone, or None if it can."""
    return NEEDS_PLANT.get(name)


class BusObserver(can.Listener):
    """Builds a record of a closed loop that someone else drives, from the frames seen.

    Args:
        codec: the DBC codec (default: the bench's).
        clock: ``"log"`` uses the frames' own timestamps (a recorded bus log); ``"arrival"``
            the time each frame reached this process; ``"auto"`` (a live bus) the frames' own
            timestamps if the first one is the current wall clock (the kernel's receive time),
            else the arrival time.
        description: what is being observed, for the dashboard's title.

    The attributes the dashboard reads are those of :class:`hil.runner.loop.ClosedLoop`:
    :meth:`snapshot` and ``builder`` (:class:`~hil.trace.TraceRow` rows, valve events,
    heartbeats). Replies are paired as the bench pairs them (:mod:`hil.runner.pairing`).
    """

    #: The dashboard shows "no true force" for a source without one.
    has_true_force = False
    #: Someone else's bus has no scenario, loop options or deadband of ours (the bus's deadband
    #: is in each snapshot): what the dashboard shows of a ClosedLoop instead.
    scenario: Scenario | None = None
    options: LoopOptions | None = None
    deadband_lbf = math.nan

    def __init__(
        self, codec: Codec | None = None, *, clock: str = "auto", description: str = "bus"
    ):
        if clock not in ("auto", "arrival", "log"):
            raise ConfigError(f"got {clock!r}; expected 'auto', 'arrival' or 'log'",
                              field="clock")
        self.codec = codec or load_codec()
        self.clock = clock
        self.description = description
        self.period_s = self.codec.cycle_time_s(LoadCell) or 0.1
        self.limits: dict[str, float] = {}
        self.builder = RecordBuilder("bus", self.period_s, math.nan, math.nan)
        self.rejected: Counter = Counter()
        self.bench_frames = 0  # LoadCell and Setpoint: the bench's (or mission's) side
        self.controller_frames = 0  # ValveCmd and ControllerStatus
        self.frames = 0
        self.before_setpoint = 0  # LoadCell frames before the first Setpoint: not judged
        self.controller_rejected: dict[str, int] = {}
        # Frames told by (ID, extended), counters wrapping where the mapping's signal does.
        self._ids = {self.codec.frame_key(t): t for t in (Setpoint, LoadCell, ValveCmd,
                                                          ControllerStatus) if self.codec.has(t)}
        # The LoadCell's counter: its role's, else an E2E scheme's own (read off the wire),
        # else none: then every frame continues the sequence (nothing on the bus tells a second
        # sender, and bus.foreign_frames is not judged) and replies pair by arrival.
        self._counter_role = self.codec.has(LoadCell, "counter")
        self._has_counter = self.codec.has_counter(LoadCell)
        self._modulus = self.codec.counter_modulus(LoadCell) if self._has_counter else 1
        self._t0: float | None = None
        self._t_last = 0.0
        self._setpoint: tuple[float, float] | None = None
        # None: Setpoint is an event frame (or absent): it cannot go stale.
        cycle = self.codec.cycle_time_s(Setpoint) if self.codec.has(Setpoint) else None
        self._setpoint_stale_s = None if cycle is None else STALE_SETPOINT_CYCLES * cycle
        self._setpoint_t = -math.inf
        self._setpoint_regulate = True
        #: LoadCell frames with no setpoint in force (Setpoint frames stopped, or Mode HOLD):
        #: recorded with a NaN setpoint, so no hold spans them.
        self.without_setpoint = 0
        self.pairing = ReplyPairing(self.builder, self._finish, seen_by=" (seen on the bus)",
                                    contract=self.codec.reply_contract)
        self._valves = (False, False)
        self._fill_opens = self._vent_opens = 0
        self._last_row: TraceRow | None = None
        self._last_status: ControllerStatus | None = None
        self._last_loadcell: tuple[int, float] | None = None  # (counter, t)
        self._candidate: tuple[int, int] | None = None  # out of sequence: (counter, run length)
        # A listener sees no wait that timed out cleanly: errors 20 ms apart had one between
        # them (python-can's Notifier waits up to its timeout per call; a dead port raises in
        # microseconds).
        self._errors = ErrorStreak(quiet_s=0.02)
        #: Why this observer stopped receiving (a bus that stayed broken, a listener that
        #: failed), or None: a watch that stopped receiving is never a pass.
        self.receiver_failed: str | None = None
        self._drops: DropCounter | None = None
        self._uncounted: dict[str, str] = {}
        self._dropped_at_close: int | None = None
        #: The newest frame's own timestamp (the kernel's receive time on a live socket).
        self.last_stamp = -math.inf
        #: Frames that had reached the socket before the watch stopped but were never read
        #: (set by whoever drained the socket after it: ``hil watch``).
        self.unread_at_stop = 0

    # -- what the receiver lost ------------------------------------------------------------------

    def count_drops(self, bus: can.BusABC) -> None:
        """Count the frames the kernel drops from ``bus``'s receive socket from now on: frames
        this observer never sees (:mod:`hil.bus.drops`). Call :meth:`close_drops` before the
        bus is shut down."""
        self._drops = DropCounter(bus)
        # A bus that cannot count its drops says so in the record (hil.bus.drops).
        self._uncounted = self._drops.unjudged()

    def close_drops(self) -> None:
        """Read the drop count a last time (the bus is about to be shut down)."""
        if self._drops is not None:
            self._dropped_at_close = self._drops.read()
            self._drops = None

    @property
    def receive_dropped(self) -> int | None:
        """Frames the receiver's socket dropped unread so far, with those left unread in it at
        the stop (:attr:`unread_at_stop`); None where the bus cannot tell (or no bus was given
        to :meth:`count_drops`: a bus log)."""
        dropped = self._drops.read() if self._drops is not None else self._dropped_at_close
        return None if dropped is None else dropped + self.unread_at_stop

    # -- feeding -------------------------------------------------------------------------------

    def on_message_received(self, msg: can.Message) -> None:
        """One frame seen on the bus (python-can ``Listener``)."""
        if self._errors.streak:
            self._errors.ok()
        self.last_stamp = msg.timestamp
        if self.clock == "auto":
            # Decided once, on the first frame: one clock for the whole observation.
            wall = abs(float(msg.timestamp or 0.0) - time.time()) < 60.0
            self.clock = "wall" if wall else "arrival"
        now = time.perf_counter() if self.clock == "arrival" else float(msg.timestamp)
        if self._t0 is None:
            self._t0 = now
        self.feed(msg, now - self._t0)

    def on_error(self, exc: Exception) -> None:
        """An error in python-can's ``Notifier`` (``Listener.on_error``); returning keeps its
        receive thread running, which an unhandled error would end for the rest of the watch.

        A transport error (``can.CanError``: a datagram on the group that is no frame, one
        glitch) is counted as ``bus_errors``; the bus is taken as broken when errors keep coming
        with no frame between them (:mod:`hil.bus.health`). Anything else is a listener's own
        failure (the log cannot be written): the observation can no longer be trusted. Either
        way :attr:`receiver_failed` says why, and the watch must stop and not pass.
        """
        if self.receiver_failed is not None:
            return
        if not isinstance(exc, can.CanError):
            self.receiver_failed = f"stopped receiving at {self.elapsed_s():.1f} s: {_why(exc)}"
            return
        self.rejected["bus_errors"] += 1
        errors = self._errors
        if errors.error(time.monotonic()):
            self.receiver_failed = (
                f"the bus stayed broken from {self.elapsed_s():.1f} s: {errors.streak} "
                f"errors in a row over {errors.broken_for_s:.2f} s, the last: {_why(exc)}")
        elif errors.spinning:
            # A broken port raises at once, every call: do not spin the receive thread on it
            # (this runs on that thread) while the streak decides.
            time.sleep(_ERROR_BACKOFF_S)

    def feed(self, msg: can.Message, t_s: float) -> None:
        """One frame, seen at ``t_s`` seconds into the observation."""
        self.frames += 1
        self._t_last = max(self._t_last, t_s)
        if msg.is_error_frame:
            self.rejected["error_frame"] += 1
            return
        frame_type = self._ids.get((msg.arbitration_id, msg.is_extended_id))
        if frame_type is None or msg.is_remote_frame:
            self.rejected["unknown_id"] += 1
            return
        try:
            frame = self.codec.decode(msg)
        except FrameError as error:
            self.rejected[error.kind] += 1
            return
        if isinstance(frame, LoadCell):
            self.bench_frames += 1
            if self._counter_role or not self._has_counter:
                counter = frame.counter if self._counter_role else 0
            else:
                counter = self.codec.wire_counter(msg)
            self._on_loadcell(frame, counter, t_s)
        elif isinstance(frame, Setpoint):
            self.bench_frames += 1
            self._setpoint = (frame.setpoint_lbf, frame.deadband_lbf)
            self._setpoint_t = t_s
            self._setpoint_regulate = frame.mode != SetpointMode.HOLD
        elif isinstance(frame, ValveCmd):
            self.controller_frames += 1
            self._on_valvecmd(frame, t_s)
        else:
            self.controller_frames += 1
            self.builder.heartbeats.append(t_s)
            self._last_status = frame
            self.controller_rejected = {
                "crc": frame.rejected_crc, "length": frame.rejected_length,
                "counter": frame.rejected_counter, "unknown": frame.rejected_unknown,
                "range": frame.rejected_range,
            }

    def feed_log(self, path: str | Path) -> BusObserver:
        """Every frame of a bus log (any format python-can reads), in file order."""
        with can.LogReader(str(path)) as reader:
            for msg in reader:
                self.on_message_received(msg)
        self.finish()
        return self

    @property
    def late_replies(self) -> int:
        """ValveCmds that came after the next LoadCell frame (their sample counts as missed)."""
        return self.pairing.late_replies

    def finish(self) -> None:
        """The last LoadCell's reply can no longer come: finish its row (and judge the misses)."""
        self.pairing.finish()

    # -- the pairing -----------------------------------------------------------------------------

    def _schedule_error(self, counter: int, t_s: float) -> float:
        """How far this LoadCell's interval is from the period (times the counter's steps).

        Intervals, not offsets from a grid: a sender whose clock runs 50 ppm fast is on time,
        not 18 ms late after an hour."""
        last = self._last_loadcell
        self._last_loadcell = (counter, t_s)
        if last is None:
            return 0.0
        steps = (counter - last[0]) % self._modulus or self._modulus
        return abs(t_s - last[1] - steps * self.period_s)

    def _out_of_sequence(self, counter: int, t_s: float) -> bool:
        """A LoadCell that does not continue the sequence judged so far: a second sender on the
        ID (or a frame sent twice). One sender's counters go up by one (by a few, on time, where
        frames were lost); a new run may start again from any counter, but only after a pause
        longer than the controller's watchdog, or when its frames keep coming and the old
        sequence's do not (:data:`RESYNC_AFTER` in a row)."""
        last = self._last_loadcell
        if last is None:
            return False
        steps = (counter - last[0]) % self._modulus
        if steps == 1 or t_s - last[1] > WATCHDOG_S:
            self._candidate = None
            return False
        if 1 < steps <= 8 and abs(t_s - last[1] - steps * self.period_s) < self.period_s / 2:
            self._candidate = None
            return False  # frames lost on the way, the same sender
        run = self._candidate
        length = (run[1] + 1 if run is not None and counter == (run[0] + 1) % self._modulus
                  else 1)
        self._candidate = (counter, length)
        if length >= RESYNC_AFTER:
            self._candidate = None
            return False  # the old sequence stopped: this is the sender now
        return True

    def _on_loadcell(self, frame: LoadCell, counter: int, t_s: float) -> None:
        if self._has_counter and self._out_of_sequence(counter, t_s):
            # Not the bench's sequence: counted, and kept out of the pairing and the schedule,
            # so the sender the loop is judged by stays the one it was.
            self.pairing.foreign("LoadCell")
            return
        self.pairing.expire()  # the frame before this one had its chance
        sched = self._schedule_error(counter, t_s)
        if self._setpoint is None:
            self.before_setpoint += 1
            return
        sp, db = self._setpoint
        nan = math.nan
        stale = self._setpoint_stale_s is not None and t_s - self._setpoint_t > \
            self._setpoint_stale_s
        if stale or not self._setpoint_regulate:
            # No setpoint in force: its rows still judge the replies, but a NaN setpoint starts
            # a new hold at each of them (NaN differs from everything), so no hold spans them
            # and none of them is out of a band (:mod:`hil.checks.evidence`).
            sp = nan
            self.without_setpoint += 1
        fill, vent = self._valves
        # What the bus cannot tell (the plant) stays NaN; the reply fills in its own fields.
        row = TraceRow(
            t_s=t_s, setpoint_lbf=sp, deadband_lbf=db, force_true_lbf=nan,
            force_measured_lbf=frame.force_lbf, estimate_lbf=nan, fill=fill, vent=vent,
            off_bottom=False, wet_weight_lbf=nan, cylinder_air_kg=nan,
            air_per_buoyancy_kg_per_lbf=nan, latency_s=nan, schedule_error_s=sched,
            sensor_fault=frame.sensor_fault)
        self.pairing.sent(counter, row, sent_s=t_s)

    def _on_valvecmd(self, frame: ValveCmd, t_s: float) -> None:
        fill, vent = frame.fill, frame.vent
        if (fill, vent) != self._valves or not self.builder.valve_events:
            if fill and not self._valves[0]:
                self._fill_opens += 1
            if vent and not self._valves[1]:
                self._vent_opens += 1
            self._valves = (fill, vent)
            self.builder.valve_events.append((t_s, fill, vent))
            event = len(self.builder.valve_events) - 1
        else:
            event = None
        answered = self.pairing.reply(frame, t_s, event=event)
        if answered is not None:
            self._finish(answered)

    def _finish(self, row: TraceRow) -> None:
        self._last_row = row
        self.builder.add_row(row)

    # -- reading -------------------------------------------------------------------------------

    def record(self) -> RunRecord:
        """The record so far (rows of LoadCell frames with a Setpoint known), with the checks
        the mapping's protocol leaves unjudged (:func:`hil.protocol.contract.unjudged_checks`)."""
        record = self.builder.build(None)
        record.not_judged = {**unjudged_checks(self.codec, bystander=True), **self._uncounted}
        record.reply_contract = self.codec.reply_contract
        return record

    def elapsed_s(self) -> float:
        """Seconds since the first frame."""
        if self._t0 is None:
            return 0.0
        if self.clock == "arrival":
            return time.perf_counter() - self._t0
        if self.clock == "wall":
            return time.time() - self._t0
        return self._t_last

    def snapshot(self) -> Snapshot:
        """The latest state seen on the bus (the dashboard's view; no true force, no air)."""
        row = self._last_row
        status = self._last_status
        common = dict(
            duration_s=0.0,
            fill=self._valves[0], vent=self._valves[1],
            fill_opens=self._fill_opens, vent_opens=self._vent_opens,
            cylinder_fraction=math.nan, air_used_g=math.nan,
            missed_replies=self.pairing.missed,
            frames_sent=self.bench_frames, frames_received=self.controller_frames,
            rejected=dict(self.rejected),
            controller_state=status.state.name if status else "?",
        )
        if row is None:
            return Snapshot(t_s=self.elapsed_s(), **common)
        return Snapshot(
            t_s=self.elapsed_s(),
            setpoint_lbf=row.setpoint_lbf, deadband_lbf=row.deadband_lbf,
            force_true_lbf=math.nan, force_measured_lbf=row.force_measured_lbf,
            estimate_lbf=row.estimate_lbf,
            off_bottom=False,
            latency_ms=row.latency_s * 1e3, schedule_error_us=row.schedule_error_s * 1e6,
            **common,
        )


def _why(error: BaseException) -> str:
    return f"{type(error).__name__}: {error}" if str(error) else type(error).__name__


def observe_log(path: str | Path, codec: Codec | None = None) -> BusObserver:
    """A :class:`BusObserver` fed with every frame of the bus log at ``path``."""
    observer = BusObserver(codec, clock="log", description=str(path))
    return observer.feed_log(path)
