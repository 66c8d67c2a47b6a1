"""Faults of the bus seam: a ``can.BusABC`` between the loop and the bus, as CANoe's interaction
layer sits between a node's application and its controller.

:class:`FaultBus` wraps the bench's open bus when a run's schedule has ``bus.*`` kinds (only
then: a run without them talks to the bus itself). The loop sets each frame's ``timestamp`` to
its run time before it sends it, so the wrapper knows, frame by frame, which windows are active;
received frames are judged by the run time of the last frame sent (the current sample).

What goes in the bus log: **the wire**. Every frame the bench put on the bus is logged as it went
out (a corrupted frame with its corrupted bytes, a duplicate twice, a delayed frame at the run
time it left, a babble frame as the babbler sent it); a frame the wrapper swallowed (silence, a
drop) is not logged, since the controller never saw it. Frames from the controller are logged by
the loop as they reached the bench; a ValveCmd lost on its way to the plant (``bus.reply_drop``)
never reached it and is not logged either. The wrapper's counts (:attr:`FaultBus.counts`, in
report.json ``bus.faults``) say how many frames each kind took, dropped or changed.

Which LoadCell frames went out valid, in sequence and at their time is what
:meth:`FaultBus.loadcell_went_out` tells the loop, sample by sample: the trace's
``loadcell_sent_ok`` column, which the fail-safe check ``safety.watchdog_close_s`` reads. The loop
awaits no reply for a LoadCell that did not go out valid (a controller must not answer it) and, in
``--fast``, plays that sample in wall-clock time, so a controller whose watchdog runs on its own
wall clock sees the silence as long as the run says it is.

Determinism: drops by probability draw from a generator seeded by the run's seed; every other kind
counts frames. In ``--fast`` a babbler's frames go out with the bench's own, as many as its rate
gives per sample; in real time it is a thread of its own.
"""

from __future__ import annotations

import threading
from collections import Counter, deque
from collections.abc import Callable

import can
import numpy as np

from hil.bus import hears_own_frames
from hil.errors import ConfigError
from hil.faults.catalogue import FaultKind, Param
from hil.faults.schedule import FaultSchedule, FaultWindow
from hil.protocol import Codec, FrameError, LoadCell, ValveCmd, ValveMode
from hil.runner.realtime import WALL_CLOCK, Clock

_EVERY_N = Param("every_n", 1, "act on every n-th frame of the window (1: every frame)", ge=1,
                 integer=True)
_WATCHDOG = "safety.watchdog_close_s"
_ANSWERS = ("bus.unsolicited_commands", "timing.counter_mismatches")

KINDS: tuple[FaultKind, ...] = (
    FaultKind("bus.silence", "no LoadCell frames go out (Setpoint frames do): the controller's "
              "watchdog must close both valves", exercises=(_WATCHDOG,)),
    FaultKind("bus.drop", "LoadCell frames are lost: each with `probability` (seeded by the run's "
              "seed), or every n-th if `every_n` > 0",
              (Param("probability", 1.0, "chance a frame is lost", ge=0.0, le=1.0),
               Param("every_n", 0, "lose every n-th frame instead (0: by probability)", ge=0,
                     integer=True)),
              exercises=(_WATCHDOG, "stability.max_settling_time_s")),
    FaultKind("bus.delay", "LoadCell frames leave `delay_ms` late (real time: on the wire; "
              "--fast: in wall-clock time before they go, so the reply's latency shows it)",
              (Param("delay_ms", 50.0, "how late each frame leaves, ms", ge=0.0, le=10_000.0),),
              exercises=("timing.response_latency_p99_ms", "timing.missed_replies")),
    FaultKind("bus.duplicate", "LoadCell frames go out twice: the copy's counter is stale, and a "
              "controller that answers it answers a frame twice", (_EVERY_N,),
              exercises=_ANSWERS),
    FaultKind("bus.reorder", "every n-th LoadCell frame is held and goes out after the next one: "
              "both are out of sequence", (Param("every_n", 10, "swap every n-th frame with "
                                                  "the one after it", ge=1, integer=True),),
              exercises=_ANSWERS),
    FaultKind("bus.bad_crc", "LoadCell frames go out with a wrong CRC byte", (_EVERY_N,),
              exercises=(*_ANSWERS, _WATCHDOG)),
    FaultKind("bus.counter_freeze", "LoadCell frames keep the counter of the window's first "
              "frame (CRC recomputed): stale frames a controller must reject",
              exercises=(*_ANSWERS, _WATCHDOG)),
    FaultKind("bus.counter_skip", "each LoadCell counter jumps `skip_by` ahead of the one the "
              "controller expects (CRC recomputed): out of sequence",
              (Param("skip_by", 1, "counter values skipped before each frame", ge=1, le=254,
                     integer=True),),
              exercises=(*_ANSWERS, _WATCHDOG)),
    FaultKind("bus.bad_dlc", "LoadCell frames go out cut to `dlc_bytes` bytes",
              (Param("dlc_bytes", 5, "the frame's length, bytes", ge=0, le=7, integer=True),
               _EVERY_N),
              exercises=(*_ANSWERS, _WATCHDOG)),
    FaultKind("bus.babble", "a babbling node floods the bus with `rate_hz` frames a second on "
              "`frame_id` (real time: its own thread; --fast: as many per sample as the rate "
              "gives, deterministic)",
              (Param("rate_hz", 1000.0, "frames per second", ge=1.0, le=20_000.0),
               Param("frame_id", 0, "its 11-bit ID (0: wins every arbitration)", ge=0, le=0x7FF,
                     integer=True)),
              exercises=("timing.response_latency_p99_ms", "timing.missed_replies")),
    FaultKind("bus.error_frames", "error frames at `rate_hz`, where the interface can send them "
              "(python-can's kvaser and pcan); refused before the run on any other",
              (Param("rate_hz", 10.0, "error frames per second", ge=0.1, le=1000.0),),
              exercises=("timing.missed_replies", "bus.rejected_frames"), realtime_only=True),
    FaultKind("bus.reply_drop", "ValveCmd frames are lost on their way to the plant, each with "
              "`probability`: the valves keep their last command; no controller can help",
              (Param("probability", 1.0, "chance a reply is lost", ge=0.0, le=1.0),),
              exercises=("timing.missed_replies",)),
)

#: Kinds that act on the bench's LoadCell frames as they are sent.
LOADCELL_KINDS = frozenset({"bus.silence", "bus.drop", "bus.delay", "bus.duplicate",
                            "bus.reorder", "bus.bad_crc", "bus.counter_freeze",
                            "bus.counter_skip", "bus.bad_dlc"})
#: python-can interfaces whose ``send`` puts an error frame on the wire for a Message with
#: ``is_error_frame`` (their drivers set the hardware's error-frame flag).
ERROR_FRAME_INTERFACES = frozenset({"kvaser", "pcan"})
_NO_ERROR_FRAMES = {
    "virtual": "python-can's virtual bus only passes Message objects between nodes; it has no "
               "wire to corrupt",
    "udp_multicast": "udp_multicast carries frames as datagrams and has no error signalling",
    "socketcan": "SocketCAN sends data frames only; error frames are the kernel's to report",
    "slcan": "the slcan protocol has no command to send an error frame",
}


#: Kinds that write the LoadCell counter (a role the bench sets), and kinds whose point is a
#: counter the controller sees repeat or go back (any counter on the wire, an E2E one too).
COUNTER_WRITING_KINDS = frozenset({"bus.counter_freeze", "bus.counter_skip"})
COUNTER_READING_KINDS = frozenset({"bus.duplicate", "bus.reorder"})


def check_protocol(schedule: FaultSchedule, codec: Codec) -> None:
    """Refuse, before the bus opens, a bus fault the protocol gives nothing to act on: a
    counter fault where the LoadCell has no counter the bench writes, a copy or a swap where
    it has no counter at all (a controller cannot tell a copy from a new frame, so nothing
    would be rejected and nothing judged; played, it would fail a controller for what the
    protocol lacks)."""
    where = codec.mapping_path.name if codec.mapping_path else "the mapping"
    for window in schedule:
        if window.kind in COUNTER_WRITING_KINDS and not codec.has(LoadCell, "counter"):
            why = ("the LoadCell's counter is the E2E scheme's own (no loadcell.counter "
                   "role), which the bench does not write" if codec.has_counter(LoadCell) else
                   "the LoadCell carries no counter (no loadcell.counter), so there is none "
                   "to change")
            raise ConfigError(f"cannot be played over {where}: {why}",
                              source=f"fault {window.spec()}")
        if window.kind in COUNTER_READING_KINDS and not codec.has_counter(LoadCell):
            raise ConfigError(
                f"cannot be played over {where}: the LoadCell carries no counter "
                "(loadcell.counter), so a controller cannot tell a copied or swapped frame "
                "from a new one", source=f"fault {window.spec()}")


def check_playable(schedule: FaultSchedule, bus_interface: str | None) -> None:
    """Refuse, before the bus opens, a bus fault the bus cannot play (``bus.error_frames`` on an
    interface that cannot send them). ``bus_interface`` is the spec's interface name (``None``:
    the in-process virtual bus)."""
    interface = bus_interface or "virtual"
    for window in schedule:
        if window.kind == "bus.error_frames" and interface not in ERROR_FRAME_INTERFACES:
            why = _NO_ERROR_FRAMES.get(interface, f"python-can's {interface} interface cannot "
                                       "send error frames")
            raise ConfigError(
                f"cannot be played on {interface}: {why}. Error frames need an adapter whose "
                f"driver sends them ({', '.join(sorted(ERROR_FRAME_INTERFACES))})",
                source=f"fault {window.spec()}")


class FaultBus(can.BusABC):
    """``bus`` with the schedule's ``bus.*`` faults played on the frames that pass.

    Args:
        bus: the bench's open bus; shut down with the wrapper.
        schedule: the run's faults (only the ``bus.*`` windows are played).
        codec: the DBC codec (the LoadCell ID; counters re-encoded with a good CRC).
        seed: the run's seed (drops by probability).
        fast: the run's clock (how delay and babble are played).
        log: called with every frame the bench put on the wire, its timestamp in run time (the
            bus log; the loop's own log of sent frames is then to be left out, see
            :meth:`received_only`).
        on_time: called with the run time of every frame the bench sends (the controller
            seam's clock, :class:`hil.faults.controller.ControllerFaults`).
        clock: the wall clock delays and babble are timed by and slept on: the loop's
            (:class:`hil.runner.realtime.Clock`), so that a test's clock drives both alike.
    """

    def __init__(self, bus: can.BusABC, schedule: FaultSchedule, codec: Codec, *, seed: int = 0,
                 fast: bool = True, log: Callable[[can.Message], None] | None = None,
                 on_time: Callable[[float], None] | None = None, clock: Clock | None = None):
        self.inner = bus
        self.clock = clock or WALL_CLOCK
        self.on_time = on_time
        self.controller_faults = None  # the controller seam's player, when it has windows
        self.windows: tuple[FaultWindow, ...] = tuple(schedule.of("bus.").windows)
        check_protocol(schedule.of("bus."), codec)
        self.codec = codec
        self.fast = fast
        self.log = log
        self.counts: Counter = Counter()
        # Told by (ID, extended), as the mapping's DBC gives them (29-bit IDs too).
        self._loadcell_key = codec.frame_key(LoadCell)
        self._valvecmd_key = codec.frame_key(ValveCmd)
        self._modulus = codec.counter_modulus(LoadCell)  # the mapping's counter width
        self._has_counter = codec.has_counter(LoadCell)
        self._max_step = codec.counter_max_delta(LoadCell)  # an own E2E counter's
        self._rng = np.random.default_rng([int(seed), 9])  # issue 9: its own stream
        self._seen: Counter = Counter()  # LoadCell frames per window, for every_n
        self._frozen: dict[int, int] = {}  # counter_freeze: window index -> frozen counter
        self._skip: dict[int, int] = {}  # counter_skip: window index -> offset so far
        self._held: can.Message | None = None  # reorder: the frame waiting for its successor
        # Real time: (due wall time, frame, whether the loop knows it), oldest first.
        self._delayed: deque[tuple[float, can.Message, bool]] = deque()
        self._now_s = 0.0  # the run time of the last frame sent (the current sample)
        self._wall_at_now = self.clock.now()
        self._went_out: int | None = None  # see loadcell_went_out
        self._last_seen: int | None = None  # the counter of the last well-formed LoadCell out
        self._tripped = False  # a watchdog close came since the last accepted LoadCell
        self._inbox: deque[can.Message] = deque()  # read ahead by _accepts, for recv
        self._hears_itself = hears_own_frames(bus)
        # Frames on the wire the loop does not know it sent (changed, copied, babbled): on a bus
        # that loops frames back their echoes end here, as the loop's own end in the loop.
        self._own: Counter = Counter()
        self._babbled: dict[int, int] = {}  # fast: babble frames sent per window
        self._babble_log: deque[can.Message] = deque()  # real time: the babbler's, to log
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._started = False
        super().__init__(channel=getattr(bus, "channel_info", "fault bus"))
        self.channel_info = f"{getattr(bus, 'channel_info', bus)} (with bus faults)"

    # -- what the loop asks ----------------------------------------------------------------------

    @property
    def receive_own_messages(self) -> bool:
        """Whether the wrapped bus loops the bench's frames back (:func:`hears_own_frames`)."""
        return hears_own_frames(self.inner)

    def loadcell_went_out(self, msg: can.Message) -> int | None:
        """The counter the LoadCell ``msg`` just passed to :meth:`send` went on the wire with
        (the one a reply echoes; a counter fault changes it), or None if it did not go out
        valid, in sequence and at its time (the trace's ``loadcell_sent_ok``)."""
        return self._went_out

    def received_only(self, log: Callable[[can.Message], None]) -> Callable[[can.Message], None]:
        """``log`` for the loop's ``on_frame``, passing only received frames: the frames the
        bench sent are logged here, as they went on the wire."""
        def on_frame(msg: can.Message) -> None:
            if msg.is_rx:
                log(msg)
        return on_frame

    # -- sending ---------------------------------------------------------------------------------

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        t = float(msg.timestamp)
        self._now_s, self._wall_at_now = t, self.clock.now()
        if not self._started:
            self._start_threads()
        if self.on_time is not None:
            self.on_time(t)
        self._release_delayed()
        if self.fast:
            self._babble_fast(t)
        if (msg.arbitration_id, msg.is_extended_id) != self._loadcell_key:
            self._out(msg, t, timeout, loops=True)
            return
        out: list[can.Message] = [msg]
        delay_s = 0.0
        for i, w in enumerate(self.windows):
            if w.kind not in LOADCELL_KINDS or not w.active(t):
                continue
            self._seen[i] += 1
            n = self._seen[i]
            out, delay_s = self._play(i, w, n, out, delay_s)
        primary = out[0] if out else None  # this sample's frame as it goes out, if it does
        if self._held is not None and self._held is not msg:
            out.append(self._held)  # reorder: the held frame goes after its successor
            self._held = None
        accepted = [self._accepts(m, t) for m in out]
        self._went_out = accepted[0] if primary is not None else None
        known = True  # the loop knows the first copy of its own frame, and takes its echo
        for m in out:
            loops = known and m is msg
            known = known and not loops
            if delay_s > 0 and self.fast:
                self.clock.sleep(delay_s)  # fast: the controller's clock sees the delay
                delay_s = 0.0
            if delay_s > 0:
                self._delayed.append((self.clock.now() + delay_s, m, loops))
            else:
                self._out(m, t, timeout, loops=loops)

    def _play(self, i: int, w: FaultWindow, n: int, out: list[can.Message],
              delay_s: float) -> tuple[list[can.Message], float]:
        kind, p = w.kind, w.params
        if not out:
            return out, delay_s
        if kind == "bus.silence":
            self.counts[kind] += len(out)
            return [], delay_s
        if kind == "bus.drop":
            every = int(p["every_n"])
            lost = (n % every == 0) if every else bool(self._rng.random() < p["probability"])
            if lost:
                self.counts[kind] += len(out)
                return [], delay_s
            return out, delay_s
        if kind == "bus.delay":
            self.counts[kind] += len(out)
            return out, delay_s + p["delay_ms"] / 1e3
        every = int(p.get("every_n", 1))
        if n % every:
            return out, delay_s
        msg = out[0]
        if kind == "bus.duplicate":
            self.counts[kind] += 1
            return [msg, _copy(msg)], delay_s
        if kind == "bus.reorder":
            if self._held is None:
                self.counts[kind] += 1
                self._held = msg
                return out[1:], delay_s
            return out, delay_s
        if kind in ("bus.bad_crc", "bus.bad_dlc"):
            self.counts[kind] += 1
        if kind == "bus.bad_crc":
            data = bytearray(msg.data)
            data[-1] ^= 0xFF
            return [_copy(msg, data=bytes(data)), *out[1:]], delay_s
        if kind == "bus.bad_dlc":
            return [_copy(msg, data=bytes(msg.data)[: int(p["dlc_bytes"])]), *out[1:]], delay_s
        try:
            frame: LoadCell = self.codec.decode(msg)
        except FrameError:  # another window corrupted it already: it stays as it is
            return out, delay_s
        if kind == "bus.counter_freeze":
            counter = self._frozen.setdefault(i, frame.counter)
        else:  # bus.counter_skip
            self._skip[i] = self._skip.get(i, 0) + int(p["skip_by"])
            counter = (frame.counter + self._skip[i]) % self._modulus
        if counter == frame.counter:  # the window's first frame goes as it is
            return out, delay_s
        self.counts[kind] += 1
        new = self.codec.encode(LoadCell(frame.force_lbf, counter, frame.saturated,
                                         frame.sensor_fault, frame.motors_running))
        return [_copy(msg, data=bytes(new.data)), *out[1:]], delay_s

    def _accepts(self, msg: can.Message, t_s: float) -> int | None:
        """The counter of the LoadCell ``msg`` going out now if a controller keeping the
        contract (docs/protocol.md) accepts it, else None. It does if the frame is well formed
        and its counter follows the last well-formed one (by one; an own E2E counter by up to
        its ``max_delta_counter``; a stale or skipped counter is rejected and resynchronised
        on), or if the controller tripped its watchdog since it
        last accepted one (it then takes any counter). A trip is known by its Mode WATCHDOG
        ValveCmd; what came in is read first, so that a close already on its way counts."""
        try:
            self.codec.decode(msg)
        except FrameError:
            return None
        if not self._has_counter:
            return 0  # nothing to be out of sequence: well formed is valid (the loop's 0)
        counter = self.codec.wire_counter(msg)  # the role's or an E2E scheme's own
        last = self._last_seen
        self._last_seen = counter
        if last is None or 1 <= (counter - last) % self._modulus <= self._max_step:
            self._tripped = False
            return counter
        self._take_waiting()
        ok = self._tripped
        self._tripped = False
        return counter if ok else None

    def _take_waiting(self) -> None:
        """Read what the bus holds now into the inbox :meth:`recv` hands out first."""
        while True:
            try:
                msg = self.inner.recv(0.0)
            except can.CanError:
                return
            if msg is None:
                return
            if self._keep(msg):
                self._inbox.append(msg)

    def _keep(self, msg: can.Message) -> bool:
        """Whether a received ``msg`` goes on to the loop (not an echo of the wrapper's own
        frames, not a lost reply); notes a watchdog close."""
        if self._own:
            key = (msg.arbitration_id, bytes(msg.data))
            if self._own[key] > 0:
                self._own[key] -= 1
                if not self._own[key]:
                    del self._own[key]
                return False
        if (msg.arbitration_id, msg.is_extended_id) == self._valvecmd_key:
            if self._reply_lost():
                return False
            try:
                frame = self.codec.decode(msg)
            except FrameError:
                return True
            if frame.mode is ValveMode.WATCHDOG:
                self._tripped = True
        return True

    def _out(self, msg: can.Message, t_s: float, timeout: float | None = None,
             *, loops: bool = False) -> None:
        """Put ``msg`` on the wire and log it at run time ``t_s``; ``loops``: the loop knows
        this frame (it passed it to :meth:`send`) and takes its echo itself."""
        self.inner.send(msg, timeout)
        if self._hears_itself and not loops:
            self._own[(msg.arbitration_id, bytes(msg.data))] += 1
        if self.log is not None:
            logged = _copy(msg)
            logged.timestamp, logged.is_rx, logged.channel = t_s, False, 0
            self.log(logged)

    def _release_delayed(self) -> None:
        delayed = self._delayed
        now = self.clock.now()
        while delayed and delayed[0][0] <= now:
            due, msg, loops = delayed.popleft()
            t_s = self._now_s + (due - self._wall_at_now)
            try:
                self._out(msg, max(t_s, float(msg.timestamp)), loops=loops)
            except can.CanError:
                self.counts["send_errors"] += 1
        while self._babble_log and self.log is not None:
            self.log(self._babble_log.popleft())

    # -- receiving -------------------------------------------------------------------------------

    def recv(self, timeout: float | None = None) -> can.Message | None:
        end = None if timeout is None else self.clock.now() + timeout
        while True:
            self._release_delayed()
            if self._inbox:
                return self._inbox.popleft()
            wait = None if end is None else max(end - self.clock.now(), 0.0)
            if self._delayed:
                until_due = max(self._delayed[0][0] - self.clock.now(), 0.0)
                wait = until_due if wait is None else min(wait, until_due)
            msg = self.inner.recv(wait)
            if msg is None:
                if end is not None and self.clock.now() >= end:
                    return None
                if end is None and not self._delayed:
                    return None
                continue
            if self._keep(msg):
                return msg

    def _reply_lost(self) -> bool:
        t = self._now_s
        for w in self.windows:
            if (w.kind == "bus.reply_drop" and w.active(t)
                    and self._rng.random() < w.params["probability"]):
                self.counts[w.kind] += 1
                return True
        return False

    # -- babble and error frames -----------------------------------------------------------------

    def _babble_fast(self, t_s: float) -> None:
        for i, w in enumerate(self.windows):
            if w.kind != "bus.babble":
                continue
            end = t_s if w.end_s is None else min(t_s, w.end_s)
            due = max(int((end - w.start_s) * w.params["rate_hz"]), 0)
            msg = _babble_frame(w)
            while self._babbled.get(i, 0) < due:
                self._babbled[i] = self._babbled.get(i, 0) + 1
                self.counts[w.kind] += 1
                try:
                    self._out(msg, t_s)
                except can.CanError:
                    self.counts["send_errors"] += 1

    def _start_threads(self) -> None:
        """Real time: the babbler and the error-frame sender, each a node of its own, timed by
        the run time the loop gives its frames."""
        self._started = True
        if self.fast:
            return
        for w in self.windows:
            if w.kind in ("bus.babble", "bus.error_frames"):
                thread = threading.Thread(target=self._node, args=(w,), daemon=True,
                                          name=f"fault-{w.kind}")
                thread.start()
                self._threads.append(thread)

    def _node(self, w: FaultWindow) -> None:
        period = 1.0 / w.params["rate_hz"]
        msg = (_babble_frame(w) if w.kind == "bus.babble"
               else can.Message(is_error_frame=True, is_extended_id=False))
        next_wall = None
        while not self._stop.is_set():
            t = self._now_s + (self.clock.now() - self._wall_at_now)
            if w.end_s is not None and t >= w.end_s:
                return
            if t < w.start_s:
                self._stop.wait(min(w.start_s - t, 0.05))
                continue
            now = self.clock.now()
            next_wall = now if next_wall is None else next_wall
            if now < next_wall:
                self._stop.wait(next_wall - now)
                continue
            try:
                if self._hears_itself:
                    self._own[(msg.arbitration_id, bytes(msg.data))] += 1
                self.inner.send(msg)
                self.counts[w.kind] += 1
                logged = _copy(msg)
                logged.timestamp, logged.is_rx, logged.channel = t, False, 0
                self._babble_log.append(logged)
            except can.CanError:
                self.counts["send_errors"] += 1
            next_wall += period

    # -- the rest of BusABC ----------------------------------------------------------------------

    def _recv_internal(self, timeout):  # pragma: no cover - recv is overridden whole
        return self.inner.recv(timeout), False

    def shutdown(self) -> None:
        self._stop.set()
        for thread in self._threads:
            thread.join(timeout=1.0)
        # What never left is counted, not lost silently.
        self.counts["delayed_never_sent"] += len(self._delayed)
        self._delayed.clear()
        try:
            self.inner.shutdown()
        finally:
            super().shutdown()

    def fault_counts(self) -> dict[str, int]:
        """Frames each kind took, dropped, changed or added, and the controller faults played
        (report.json ``bus.faults``)."""
        counts = Counter(self.counts)
        if self.controller_faults is not None:
            counts.update(self.controller_faults.counts)
        return {k: int(v) for k, v in sorted(counts.items()) if v}


def _babble_frame(w: FaultWindow) -> can.Message:
    return can.Message(arbitration_id=int(w.params["frame_id"]), data=bytes(8),
                       is_extended_id=False)


def _copy(msg: can.Message, data: bytes | None = None) -> can.Message:
    # A CAN FD frame stays one (a classic copy of it would be a length error, not the fault).
    return can.Message(timestamp=msg.timestamp, arbitration_id=msg.arbitration_id,
                       is_extended_id=msg.is_extended_id, is_remote_frame=msg.is_remote_frame,
                       is_error_frame=msg.is_error_frame, is_rx=msg.is_rx,
                       is_fd=msg.is_fd, bitrate_switch=msg.bitrate_switch,
                       data=msg.data if data is None else data,
                       dlc=len(msg.data) if data is None else len(data))


def check_seams(schedule: FaultSchedule, bus_spec: str | None, controller: str, *,
                fast: bool, codec: Codec | None = None) -> None:
    """Refuse, before the bus opens, a bus or controller fault this run cannot play: a kind
    that needs real time in ``--fast``, error frames on an interface that cannot send them, a
    controller fault on a controller the bench cannot signal, and (with the run's ``codec``) a
    counter fault its protocol has no counter for (:func:`check_protocol`)."""
    from hil.bus.open import parse_bus_spec
    from hil.faults.catalogue import catalogue
    from hil.faults.controller import check_controller_faults

    kinds = catalogue()
    for window in schedule.of("bus.", "controller."):
        if fast and kinds[window.kind].realtime_only:
            raise ConfigError("can only be played in real time (drop --fast)",
                              source=f"fault {window.spec()}")
    interface = (None if bus_spec is None else "slcan" if bus_spec == "slcan-pty"
                 else parse_bus_spec(bus_spec).interface)
    check_playable(schedule.of("bus."), interface)
    if codec is not None:
        check_protocol(schedule.of("bus."), codec)
    check_controller_faults(schedule, bus_spec, controller)


def with_faults(bus: can.BusABC, schedule: FaultSchedule, codec: Codec, controller, *,
                seed: int, fast: bool, log: Callable[[can.Message], None] | None,
                clock: Clock | None = None,
                ) -> tuple[FaultBus, Callable[[can.Message], None] | None]:
    """``bus`` wrapped to play the schedule's bus and controller faults, and the ``on_frame``
    the loop is to log with (received frames only: the wrapper logs the wire's)."""
    from hil.faults.controller import ControllerFaults

    player = ControllerFaults(controller, schedule) if schedule.of("controller.") else None
    fault_bus = FaultBus(bus, schedule, codec, seed=seed, fast=fast, log=log,
                         on_time=player.at if player else None, clock=clock)
    if player is not None:
        # Continued before the runner stops it: a stopped process takes no SIGTERM.
        stop = controller.stop

        def stop_continued(*args, **kwargs):
            player.close()
            stop(*args, **kwargs)

        controller.stop = stop_continued
        fault_bus.controller_faults = player
    return fault_bus, (fault_bus.received_only(log) if log is not None else None)
