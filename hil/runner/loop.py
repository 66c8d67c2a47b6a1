"""The closed loop: the bench plays the plant and the load cell against a controller on a bus.

One code path, two clocks:

- **fast** (simulated time, lock-step): after each LoadCell frame the bench waits, with a
  wall-clock timeout, for the ValveCmd that echoes its counter, then applies it at the sample time
  plus a modelled controller latency. Runs as fast as the bus allows and is bit-reproducible.
- **realtime**: LoadCell frames leave on absolute wall-clock deadlines (sleep, then spin the last
  part); every ValveCmd is applied to the plant at the moment it arrived. The bench measures its
  own lateness on every frame, so a late bench makes the run inconclusive, not the controller bad.

The plant always advances on the nominal sample grid plus the command arrival times, so the
physics is the same in both clocks.
"""

from __future__ import annotations

import math
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

import can

from hil.bus import hears_own_frames
from hil.bus.drops import DropCounter, unread_before
from hil.bus.health import ErrorStreak
from hil.checks.builder import RecordBuilder
from hil.checks.record import RunRecord
from hil.errors import ConfigError, ControllerError
from hil.faults.schedule import FaultSchedule
from hil.faults.sensor import encode_loadcell
from hil.plant import gas
from hil.plant.model import PlantModel, PlantState
from hil.protocol import (
    WATCHDOG_S,
    Codec,
    ControllerStatus,
    FrameError,
    LoadCell,
    Setpoint,
    SetpointMode,
    ValveCmd,
)
from hil.protocol.contract import unjudged_checks
from hil.runner.pairing import DEAD_AFTER_MISSED, ReplyPairing
from hil.runner.reaction import ReactionTimes
from hil.runner.realtime import WALL_CLOCK, Clock
from hil.scenarios import Scenario
from hil.sensors.loadcell import LoadCell as LoadCellSensor
from hil.trace import TraceRow
from hil.units import n_to_lbf

#: Fast mode: when after its sample a reply takes effect (the modelled controller latency); the
#: one default of ``hil run --latency-ms``, :class:`hil.runner.run.RunOptions` and the plugin.
CONTROLLER_LATENCY_S = 0.01
#: Fast mode: the wall-clock wait for each reply. Below the controller's watchdog
#: (docs/protocol.md), so a controller that got its LoadCell never trips it while the bench
#: waits: a watchdog close coming inside the wait would be the controller's, not its reply.
REPLY_TIMEOUT_S = WATCHDOG_S / 2
#: How many of its own recent frames the bench recognises when the bus loops them back
#: (udp_multicast does): at 1 kHz, about half a second of frames.
REMEMBER_SENT = 1024
#: The channel of every frame in the bus log: one bus, one channel, whatever the transport calls
#: it. python-can's writers make it channel 1 in BLF and ASC and ``can0`` in candump's ``.log``
#: (so ``canplayer vcan0=can0`` replays all of it), and read it back as 0 (``can0``).
LOG_CHANNEL = 0
#: Once receive errors keep coming (``ErrorStreak.spinning``), rest this long between tries: a
#: broken transport raises at once, and the loop must not spin on it until it is taken as
#: broken.
_ERROR_BACKOFF_S = 0.005


@dataclass(frozen=True)
class LoopOptions:
    """How the loop runs.

    Attributes:
        fast: simulated time in lock-step (True) or wall-clock real time (False).
        controller_latency_s: fast only: when after the sample a reply takes effect.
        reply_timeout_s: fast only: wall-clock wait for each reply.
        dead_after_missed: fast only: consecutive missed replies (each a whole reply timeout of
            wall clock) after which the controller is reported as stopped and the rest of the
            run no longer waits for it. Both clocks also apply the pairing's time rule
            (:data:`hil.runner.pairing.DEAD_AFTER_S`), which alone decides in real time.
        setpoint_period_s: Setpoint frames go out on every change and at least this often.
        spin_s: realtime only: the last part before a deadline is spent spinning, not sleeping.
    """

    fast: bool = True
    controller_latency_s: float = CONTROLLER_LATENCY_S
    reply_timeout_s: float = REPLY_TIMEOUT_S
    dead_after_missed: int = DEAD_AFTER_MISSED
    setpoint_period_s: float = 1.0
    spin_s: float = 0.002


@dataclass
class Snapshot:
    """The latest state of the loop, for a dashboard to read (replaced whole, never mutated)."""

    t_s: float = 0.0
    duration_s: float = 0.0
    setpoint_lbf: float = math.nan
    deadband_lbf: float = math.nan
    force_true_lbf: float = math.nan
    force_measured_lbf: float = math.nan
    estimate_lbf: float = math.nan
    fill: bool = False
    vent: bool = False
    fill_opens: int = 0
    vent_opens: int = 0
    off_bottom: bool = False
    cylinder_fraction: float = 1.0
    air_used_g: float = 0.0
    latency_ms: float = math.nan
    schedule_error_us: float = math.nan
    missed_replies: int = 0
    frames_sent: int = 0
    frames_received: int = 0
    rejected: dict[str, int] = field(default_factory=dict)
    controller_state: str = "?"
    #: The faults active at ``t_s``: (kind, when it ends; None: at the end of the run).
    faults: tuple[tuple[str, float | None], ...] = ()


@dataclass
class LoopResult:
    """What the loop hands back: the record, bus statistics and how it ended."""

    record: RunRecord
    rejected: Counter
    frames_sent: int
    frames_received: int
    aborted: bool
    wall_s: float
    reaction_s: ReactionTimes  # bounded: exact figures for ordinary runs
    late_replies: int = 0  # ValveCmds that came after the next LoadCell left (counted missed)
    own_frames_seen: int = 0  # the bench's own frames looped back (udp_multicast does)
    watchdog_closes: int = 0  # Mode WATCHDOG ValveCmds closing both valves (never a reply)
    # LoadCell frames whose force the DBC cannot carry, packed raw (sensor.out_of_range)
    loadcells_packed_raw: int = 0
    # Frames the kernel dropped from the bench's receive socket during the run (hil.bus.drops);
    # None where the bus cannot tell (virtual: nothing is dropped; slcan: not known).
    receive_dropped: int | None = None


@dataclass(slots=True, eq=False)
class _Run:
    """What one :meth:`ClosedLoop.run` changes as it goes; a fresh one each run, swapped in
    whole, so a dashboard reading it on another thread sees one run's state."""

    builder: RecordBuilder
    pairing: ReplyPairing
    state: PlantState  # the plant's, replaced at every step
    t0: float  # wall clock at the start
    now: float = 0.0  # fast: the current sample's time
    valves: tuple[bool, bool] = (False, False)  # (fill, vent) as applied to the plant
    fill_opens: int = 0
    vent_opens: int = 0
    sent: int = 0
    received: int = 0
    own_frames_seen: int = 0
    # The bench's recent frames by (ID, data), with how many copies may still come back, so
    # that a looped-back echo is told from another sender's frame on the same ID by content.
    sent_frames: dict[tuple[int, bytes], int] = field(default_factory=dict)
    sent_order: deque = field(default_factory=deque)
    sent_window: dict[tuple[int, bytes], int] = field(default_factory=dict)  # sends remembered
    rejected: Counter = field(default_factory=Counter)
    last_rejection: str = ""  # why the last frame was rejected, for an error that needs it
    reaction_s: ReactionTimes = field(default_factory=ReactionTimes)
    last_row: TraceRow | None = None
    last_status: ControllerStatus | None = None
    bus_dead: bool = False
    recv_errors: ErrorStreak = field(default_factory=ErrorStreak)
    send_errors: ErrorStreak = field(default_factory=ErrorStreak)
    bus_failure: tuple[float, str] | None = None  # (t_s, what) until it is known who failed
    loadcells_packed_raw: int = 0
    # (run time, wall time) of the last LoadCell that went out valid (bus faults only).
    wire_anchor: tuple[float, float] = (0.0, 0.0)


class ClosedLoop:
    """Runs one scenario against the controller on ``bus``.

    Args:
        scenario: setpoints, disturbances, duration.
        model: the plant.
        sensor: the load cell.
        bus: an open python-can bus with the controller on it.
        codec: the DBC codec.
        deadband_lbf: the deadband sent in Setpoint frames.
        options: clock and timeouts.
        on_frame: called with every frame sent or received (timestamps in run time), e.g. a
            python-can writer.
        on_sample: called with each finished :class:`~hil.trace.TraceRow`.
        controller_gone: returns why the controller is gone (a process that exited), or None.
        faults: the run's fault windows, for the record and a dashboard (they act through the
            sensor and the plant the runner wrapped, :mod:`hil.faults`).
        clock: the wall clock the loop reads and sleeps on (default: the real one); a test
            injects a host stall through it.
    """

    # What a dashboard reads besides the above (hil.dashboard.source.DashboardSource).
    #: The bench plays the plant: its true force and the cylinder are known.
    has_true_force = True
    description = "the bench's closed loop"
    #: Frames the controller reports it rejected: the bench does not read them.
    controller_rejected: Mapping[str, int] = MappingProxyType({})

    def __init__(
        self,
        scenario: Scenario,
        model: PlantModel,
        sensor: LoadCellSensor,
        bus: can.BusABC,
        codec: Codec,
        *,
        deadband_lbf: float,
        options: LoopOptions | None = None,
        on_frame: Callable[[can.Message], None] | None = None,
        on_sample: Callable[[TraceRow], None] | None = None,
        controller_gone: Callable[[], str | None] | None = None,
        faults: FaultSchedule | None = None,
        clock: Clock | None = None,
    ):
        self.scenario = scenario
        self.model = model
        self.sensor = sensor
        self.bus = bus
        self.codec = codec.endpoint()  # the bench's own end: its E2E counters are its own
        self.deadband_lbf = deadband_lbf
        self.options = options or LoopOptions()
        self.on_frame = on_frame
        self.on_sample = on_sample
        self.controller_gone = controller_gone
        self.faults = faults or FaultSchedule()
        self.clock = clock or WALL_CLOCK
        self._now = self.clock.now
        #: The limits the run will be judged by (set by the runner); a dashboard reads them.
        self.limits: dict[str, float] = dict(scenario.limit_overrides())
        self._run: _Run | None = None
        self._air_per_buoyancy_at = math.nan
        self._air_per_buoyancy_kg_per_lbf = math.nan
        self.period_s = sensor.period_s
        # Spin at most a fifth of a period: at 1 kHz a 2 ms spin would starve the controller.
        self._spin_s = min(self.options.spin_s, self.period_s / 5.0)
        # Time kept free before each deadline to build the frame (and to spin).
        self._guard_s = min(self._spin_s + 0.0003, self.period_s / 3.0)
        # Frames are told by (ID, extended): a DBC may use 29-bit IDs, and an 11-bit frame
        # with the number of a 29-bit message is another frame.
        self._ids = {codec.frame_key(ValveCmd): ValveCmd}
        if codec.has(ControllerStatus):
            self._ids[codec.frame_key(ControllerStatus)] = ControllerStatus
        self._own_ids = {codec.frame_key(LoadCell): "LoadCell"}
        self._sends_setpoint = codec.has(Setpoint)
        if self._sends_setpoint:
            self._own_ids[codec.frame_key(Setpoint)] = "Setpoint"
        self._counter_modulus = codec.counter_modulus(LoadCell)
        self._setpoint_modulus = codec.counter_modulus(Setpoint) if self._sends_setpoint else 1
        self._hears_itself = hears_own_frames(bus)

    @property
    def builder(self) -> RecordBuilder | None:
        """The record of the current (or last) run as it grows; None before the first run."""
        run = self._run
        return run.builder if run is not None else None

    # -- the run -------------------------------------------------------------------------------

    def run(self, stop: threading.Event | None = None) -> LoopResult:
        """Run to the end of the scenario, or until ``stop`` is set or Ctrl-C.

        Raises:
            ControllerError: in fast mode, if the controller never answers a LoadCell frame:
                lock-step needs the reply contract, so such a controller must run in real time.
        """
        opts = self.options
        model, sensor, period = self.model, self.sensor, self.period_s
        state = model.initial_state()
        first = model.observe(state)
        builder = RecordBuilder(
            "fast" if opts.fast else "realtime",
            period,
            state.cylinder_air_kg,
            n_to_lbf(first.buoyancy_n),
        )
        contract = self.codec.reply_contract
        if contract == "event" and opts.fast:
            raise ConfigError(
                "the mapping's reply contract is event (no reply per LoadCell): such a "
                "controller runs in real time only (--realtime)", field="contract.reply")
        builder.faults = self.faults.windows
        pairing = ReplyPairing(
            builder,
            self._finish,
            dead_after_missed=opts.dead_after_missed if opts.fast else None,
            gone=self.controller_gone,
            on_never_answered=self._never_answered if opts.fast else None,
            contract=contract,
        )
        samples = round(self.scenario.duration_s / period)
        setpoint_counter = 0
        last_setpoint: tuple[float, float] | None = None
        last_setpoint_t = -math.inf
        aborted = False
        wall_start = self._now()
        drops = DropCounter(self.bus)
        self._run = run = _Run(builder, pairing, state, t0=wall_start,
                               wire_anchor=(0.0, wall_start))
        # A bus-fault seam (hil.faults.bus) says which LoadCell frames went out valid, and with
        # which counter.
        went_out = getattr(self.bus, "loadcell_went_out", None)
        nan = math.nan
        try:
            for k in range(samples):
                if stop is not None and stop.is_set():
                    aborted = True
                    break
                t = k * period
                deadline = run.t0 + t
                if opts.fast:
                    run.now = t
                else:
                    # Take replies until just before the deadline, leaving time to build the
                    # frame, so that the frame leaves on the deadline itself.
                    self._receive_until(deadline - self._guard_s)
                # Both are empty on most samples; the checks here spare two calls per sample.
                if pairing.pending:
                    pairing.expire(k)
                if run.bus_failure is not None:
                    self._settle_bus_failure(final=False)
                self._advance_to(t)
                sp = self.scenario.setpoint.setpoint_lbf(t)
                if self._sends_setpoint and ((sp, self.deadband_lbf) != last_setpoint or (
                    t - last_setpoint_t >= opts.setpoint_period_s - 1e-9
                )):
                    # Ahead of its LoadCell (by the guard time in real time), so the
                    # controller holds the new setpoint when the sample comes.
                    self._send(
                        Setpoint(sp, self.deadband_lbf, SetpointMode.REGULATE,
                                 setpoint_counter % self._setpoint_modulus), t)
                    setpoint_counter += 1
                    last_setpoint, last_setpoint_t = (sp, self.deadband_lbf), t
                plant = run.state
                out = model.observe(plant)
                reading = sensor.sample(t, out.reaction_force_n)
                counter = k % self._counter_modulus
                frame, raw = encode_loadcell(self.codec, LoadCell(
                    reading.force_lbf, counter, reading.saturated, reading.fault,
                    reading.motors_running))
                run.loadcells_packed_raw += raw
                if not opts.fast:
                    self.clock.sleep_until(deadline, spin_s=self._spin_s)
                sent_wall = self._send_message(frame, t)
                fill, vent = run.valves
                # The row as it reads if no reply comes; the reply fills in its own fields.
                # Positional, in TraceRow's order: a named tuple's keyword call costs more than
                # twice as much (docs/performance.md, second pass).
                row = TraceRow(
                    t,  # t_s
                    sp,  # setpoint_lbf
                    self.deadband_lbf,
                    n_to_lbf(out.reaction_force_n),  # force_true_lbf
                    reading.force_lbf,  # force_measured_lbf
                    nan,  # estimate_lbf
                    fill,
                    vent,
                    out.off_bottom,
                    n_to_lbf(out.wet_weight_n),  # wet_weight_lbf
                    plant.cylinder_air_kg,
                    self._air_per_buoyancy(out.ambient_pressure_pa),
                    nan,  # latency_s
                    0.0 if opts.fast else sent_wall - deadline,  # schedule_error_s
                    nan,  # fill_effective
                    nan,  # vent_effective
                    reading.fault,  # sensor_fault
                    reading.invalid,  # reading_invalid
                )
                if went_out is not None:
                    # The counter it went out with (a counter fault changes it), or None.
                    wire_counter = went_out(frame)
                    if wire_counter is None:
                        self._off_the_wire(row, t)
                        continue
                    counter = wire_counter
                    run.wire_anchor = (t, sent_wall)
                builder.loadcell_sent(k, t, sent_wall)
                pairing.sent(counter, row, sent_s=sent_wall, k=k)
                if opts.fast:
                    self._await_reply(counter)
            else:
                if not opts.fast:
                    self._receive_until(run.t0 + samples * period)
                builder.loadcell_stream_ended(samples * period, self._now())
            pairing.finish()
            self._advance_to(samples * period if not aborted else run.state.t_s)
        except KeyboardInterrupt:
            aborted = True
            pairing.finish()
        # Frames that came after this are not the run's, so not the record's loss either.
        receive_ended_wall = time.time()
        if run.bus_failure is not None:
            self.clock.sleep(0.2)  # the run is over: a dying process may now take its moment
        self._settle_bus_failure(final=True)
        builder.final_cylinder_air_kg = run.state.cylinder_air_kg
        record = builder.build(None if aborted else self.scenario.duration_s)
        # A bus that cannot count what it drops says so (hil.bus.drops), not nothing at all.
        record.not_judged = {**unjudged_checks(self.codec), **drops.unjudged()}
        record.reply_contract = contract  # what controller.failures needs to see nobody there
        return LoopResult(
            record=record,
            rejected=run.rejected,
            frames_sent=run.sent,
            frames_received=run.received,
            aborted=aborted,
            wall_s=self._now() - wall_start,
            reaction_s=run.reaction_s,
            late_replies=pairing.late_replies,
            own_frames_seen=run.own_frames_seen,
            watchdog_closes=pairing.watchdog_closes,
            loadcells_packed_raw=run.loadcells_packed_raw,
            receive_dropped=self._receive_lost(drops, receive_ended_wall),
        )

    def _receive_lost(self, drops: DropCounter, ended_wall: float) -> int | None:
        """Frames the kernel dropped from the bench's socket, and, in real time, those still
        queued that came more than a period before the end: the loop had fallen behind reading
        them, so they are missing from the record too (None: the bus cannot tell)."""
        dropped = drops.read()
        if dropped is None or self.options.fast:
            return dropped
        return dropped + unread_before(self.bus, ended_wall - self.period_s)

    # -- plant ---------------------------------------------------------------------------------

    def _air_per_buoyancy(self, pressure_pa: float) -> float:
        """kg of air per lbf of buoyancy at ``pressure_pa``; the same every sample unless the
        depth changes, so the last answer is kept."""
        if pressure_pa != self._air_per_buoyancy_at:
            model = self.model
            self._air_per_buoyancy_at = pressure_pa
            self._air_per_buoyancy_kg_per_lbf = 1.0 / n_to_lbf(
                gas.buoyancy_per_air_mass_n_per_kg(
                    pressure_pa, model.temperature_k, model.water_density))
        return self._air_per_buoyancy_kg_per_lbf

    def _advance_to(self, t_s: float) -> None:
        run = self._run
        state: PlantState = run.state
        if t_s > state.t_s:
            fill, vent = run.valves
            run.state = self.model.step(state, fill, vent, t_s - state.t_s)

    def _apply(self, fill: bool, vent: bool, t_s: float) -> int | None:
        """The valves change at ``t_s``: run the plant up to then on the old command. Returns
        the index of the valve event this made, None if the valves stayed as they were."""
        self._advance_to(t_s)
        run = self._run
        valve_events = run.builder.valve_events
        if (fill, vent) != run.valves or not valve_events:
            was_fill, was_vent = run.valves
            if fill and not was_fill:
                run.fill_opens += 1
            if vent and not was_vent:
                run.vent_opens += 1
            run.valves = (fill, vent)
            valve_events.append((max(t_s, run.state.t_s), fill, vent))
            return len(valve_events) - 1
        return None

    # -- bus -----------------------------------------------------------------------------------

    def _send(self, frame, t_s: float) -> float:
        return self._send_message(self.codec.encode(frame), t_s)

    def _remember(self, msg: can.Message) -> None:
        """``msg`` left: its echo is the bench's own frame. Called only on a bus that loops
        frames back; elsewhere nothing is kept, and any frame on the bench's IDs is another
        sender's."""
        run = self._run
        key = (msg.arbitration_id, bytes(msg.data))
        sent = run.sent_frames
        sent[key] = sent.get(key, 0) + 1
        order = run.sent_order
        order.append(key)
        window = run.sent_window
        window[key] = window.get(key, 0) + 1
        if len(order) > REMEMBER_SENT:
            # The oldest send leaves the memory. Copies still expected of its key are at most
            # the sends of it still remembered (echoes come back oldest first); an identical
            # frame sent twice in the window (a LoadCell counter wraps every 256) whose first
            # echo came must keep its second.
            old = order.popleft()
            still = window[old] - 1
            if still:
                window[old] = still
                if sent.get(old, 0) > still:
                    sent[old] = still
            else:
                del window[old]
                sent.pop(old, None)

    def _own_echo(self, msg: can.Message) -> bool:
        """``msg``, on one of the bench's IDs, is a copy of a frame it sent (each copy once)."""
        sent = self._run.sent_frames
        key = (msg.arbitration_id, bytes(msg.data))
        left = sent.get(key, 0)
        if not left:
            return False
        sent[key] = left - 1  # the entry itself goes when the frame leaves the memory
        return True

    def _send_message(self, msg: can.Message, t_s: float) -> float:
        """Send ``msg``; return the wall time just before it went to the bus."""
        msg.timestamp = t_s
        msg.is_rx = False  # so the bus log tells the bench's frames from the controller's
        wall = self._now()
        run = self._run
        if run.bus_dead:
            return wall
        try:
            self.bus.send(msg)
        except can.CanError as error:
            self._bus_error(run.send_errors, error)
            return wall
        if run.send_errors.streak:
            run.send_errors.ok()
        run.sent += 1
        if self._hears_itself:  # only a frame that left can come back as its echo
            self._remember(msg)
        if self.on_frame is not None:
            # After the send: the channel is the log's, not a routing request to the bus.
            msg.channel = LOG_CHANNEL
            self.on_frame(msg)
        return wall

    def _recv(self, timeout: float) -> can.Message | None:
        """``bus.recv`` that counts a transport error and waits on for the rest of ``timeout``;
        a bus that stays broken becomes a recorded failure, not a crash."""
        run = self._run
        if run.bus_dead:
            if timeout > 0 and not self.options.fast:
                self.clock.sleep(timeout)
            return None
        deadline = self._now() + timeout
        while True:
            try:
                msg = self.bus.recv(timeout=timeout)
            except can.CanError as error:
                # One bad datagram (a stray byte sent to a udp_multicast group) or one glitch:
                # counted, and the wait goes on, so that the reply it was waiting for counts.
                streak = run.recv_errors
                if self._bus_error(streak, error):
                    return None
                timeout = deadline - self._now()
                if streak.spinning and timeout > 0:
                    self.clock.sleep(min(_ERROR_BACKOFF_S, timeout))
                    timeout = deadline - self._now()
                if timeout <= 0:
                    return None
                continue
            if run.recv_errors.streak:
                run.recv_errors.ok()
            return msg

    def _bus_error(self, streak: ErrorStreak, error: Exception) -> bool:
        """Count one transport error; True (and the bus failed) once errors keep coming."""
        run = self._run
        run.rejected["bus_errors"] += 1
        if not streak.error(self._now()):
            return False
        self._bus_failed(
            f"the bus failed: {streak.streak} errors in a row over "
            f"{streak.broken_for_s:.2f} s, the last: {error}")
        return True

    def _bus_failed(self, why: str) -> None:
        # A controller that dies can take its end of the bus with it (an slcan pty closes).
        # Let the plant run on with the valves as they were, and say which it was once known:
        # a killed process closes its end a moment before it can be reaped, and the loop must
        # not wait for that.
        run = self._run
        run.bus_dead = True
        if run.pairing.stop():
            run.bus_failure = (run.state.t_s, why)

    def _settle_bus_failure(self, final: bool) -> None:
        """Record a pending bus failure as what the controller says happened, or, at the end,
        as the bus error itself."""
        run = self._run
        if run.bus_failure is None:
            return
        t_s, fallback = run.bus_failure
        gone = self.controller_gone() if self.controller_gone is not None else None
        if gone is None and not final:
            return
        run.builder.controller_failures.append((t_s, gone or fallback))
        run.bus_failure = None

    def _handle(self, msg: can.Message, wall: float) -> int | None:
        """Decode and act on one received frame; return the counter it answered, if any."""
        run = self._run
        fast = self.options.fast
        run.received += 1
        run_t = run.now if fast else wall - run.t0
        key = (msg.arbitration_id, msg.is_extended_id)
        frame_type = self._ids.get(key)
        if frame_type is None or msg.is_error_frame or msg.is_remote_frame:
            if msg.is_error_frame:
                run.rejected["error_frame"] += 1
                run.last_rejection = "an error frame"
            elif key in self._own_ids:
                if self._own_echo(msg):
                    # udp_multicast loops a node's own frames back to it: not a bad frame,
                    # and not logged again (it was logged when sent).
                    run.own_frames_seen += 1
                    return None
                else:
                    # Another sender on the bench's ID: its frame reaches the controller too.
                    run.pairing.foreign(self._own_ids[key])
            else:
                run.rejected["unknown_id"] += 1
                run.last_rejection = (
                    f"ID {msg.arbitration_id:#x} is "
                    + ("an extended (29-bit) ID the mapping does not read" if msg.is_extended_id
                       else "a standard (11-bit) ID the mapping does not read"))
            self._log(msg, run_t)
            return None
        try:
            frame = self.codec.decode(msg)
        except FrameError as error:
            run.rejected[error.kind] += 1
            run.last_rejection = str(error)
            self._log(msg, run_t)
            return None
        if isinstance(frame, ControllerStatus):
            at = run_t + (self.options.controller_latency_s if fast else 0.0)
            run.builder.heartbeats.append(at)
            run.last_status = frame
            self._log(msg, at)
            return None
        apply_at = run.now + self.options.controller_latency_s if fast else run_t
        self._log(msg, apply_at)
        # Whoever sent it, the plant obeys it, as a valve driver obeys the bus; the pairing
        # says whether it answered anything, and marks the event it made if not.
        event = self._apply(frame.fill, frame.vent, apply_at)
        if not fast:
            run.reaction_s.append(self._now() - wall)
        # After the plant has the command: the bookkeeping is not part of the reaction time.
        answered = run.pairing.reply(frame, wall, event=event, at_s=apply_at)
        if answered is None:
            return None
        self._finish(answered)
        return run.pairing.last_answered

    def _log(self, msg: can.Message, t_s: float) -> None:
        """Log a received frame as received (``is_rx``) on the log's one channel. The echo of a
        frame the bench sent never comes here (:meth:`_handle`): it was logged when sent, and a
        bus log holds each frame once."""
        if self.on_frame is None:
            return
        msg.timestamp = t_s
        msg.is_rx = True
        msg.channel = LOG_CHANNEL
        self.on_frame(msg)

    def _off_the_wire(self, row: TraceRow, t_s: float) -> None:
        """A bus fault kept the sample's LoadCell off the wire, or sent it corrupted or out of
        sequence: no reply is due (a controller must not answer it). In fast mode the sample
        takes its wall-clock time, counted from the last frame that went out valid, so that a
        controller's watchdog, which runs on its own wall clock, sees the silence as long as
        the run says it is; whatever it sends meanwhile is taken at the sample's time. The
        frames after go half a period early, so that none goes out on the moment a watchdog
        of whole periods trips (which would make the controller's answer a race)."""
        self._finish(row._replace(loadcell_sent_ok=False))
        if self.options.fast:
            anchor_t, anchor_wall = self._run.wire_anchor
            self._receive_until(anchor_wall + (t_s - anchor_t) + self.period_s / 2)

    def _await_reply(self, counter: int) -> None:
        """Fast mode: wait (wall clock) for the ValveCmd echoing ``counter``."""
        pairing = self._run.pairing
        timeout = 0.0 if pairing.dead else self.options.reply_timeout_s
        deadline = self._now() + timeout
        while True:
            remaining = deadline - self._now()
            msg = self._recv(max(remaining, 0.0))
            if msg is None:
                break
            if self._handle(msg, self._now()) == counter:
                # A heartbeat is sent before the reply, so it has been handled already; any
                # other frame waits for the next sample instead of costing a poll here.
                return
        pairing.expire(None)

    def _receive_until(self, deadline_wall: float) -> None:
        """Realtime: take frames as they come until ``deadline_wall``."""
        while True:
            remaining = deadline_wall - self._now()
            if remaining <= 0:
                return
            msg = self._recv(remaining)
            if msg is not None:
                self._handle(msg, self._now())

    def _never_answered(self, gone: str | None) -> None:
        """Fast mode: the dead rule fired before any LoadCell frame was answered."""
        run = self._run
        pairing = run.pairing
        mismatched = pairing.counter_mismatches
        foreign = pairing.builder.foreign_frames.get("LoadCell", 0)
        rejected = {k: v for k, v in run.rejected.items() if v}
        if gone:
            why = f"; the controller {gone}"
        elif foreign:
            why = (f"; {foreign} LoadCell frames from another sender came on the bench's ID "
                   f"({self.codec.frame_id(LoadCell):#05x}): a controller rejects counters out "
                   "of sequence, or answers that sender. Take the other LoadCell sender off "
                   "the bus")
        elif mismatched:
            why = (f"; {mismatched} ValveCmd frames came, but none echoed the counter of "
                   "the LoadCell frame it answers. A controller that does not honour the "
                   "reply contract can only be run with --realtime")
        elif rejected:
            kinds = ", ".join(f"{k}: {v}" for k, v in sorted(rejected.items()))
            why = (f"; {sum(rejected.values())} frames came that the bench rejected ({kinds}; "
                   f"the last: {run.last_rejection}). The controller may be answering, but "
                   "not in frames the DBC allows: an 11-bit ID, classic CAN (not FD), 8 bytes "
                   "ending in a good CRC (docs/protocol.md)")
        else:
            why = (". Is the controller on this bus? One that does not answer every frame "
                   "can only be run with --realtime")
        raise ControllerError(
            "no ValveCmd answered the first "
            f"{pairing.consecutive_missed} LoadCell frames (waited "
            f"{self.options.reply_timeout_s:g} s for each). In --fast mode the bench waits "
            "for a ValveCmd echoing each LoadCell counter (the reply contract, "
            "docs/protocol.md)" + why
        )

    def _finish(self, row: TraceRow) -> None:
        run = self._run
        # What the valves do with the row's command: the same as told, unless a fault says
        # otherwise (hil.faults.plant), so a check can tell a stuck valve from a bad command.
        row = row.with_effective(*self.model.effective_valves(row.t_s, row.fill, row.vent))
        run.last_row = row
        run.builder.add_row(row)
        if self.on_sample is not None:
            self.on_sample(row)

    def snapshot(self) -> Snapshot:
        """The loop's latest state, built on the caller's thread from references the loop
        swaps atomically: a dashboard never slows the loop down or blocks it."""
        run = self._run
        row = run.last_row if run is not None else None
        if row is None:
            return Snapshot(duration_s=self.scenario.duration_s)
        builder = run.builder
        cylinder = row.cylinder_air_kg
        status = run.last_status
        fill, vent = run.valves
        return Snapshot(
            t_s=row.t_s,
            duration_s=self.scenario.duration_s,
            setpoint_lbf=row.setpoint_lbf,
            deadband_lbf=row.deadband_lbf,
            force_true_lbf=row.force_true_lbf,
            force_measured_lbf=row.force_measured_lbf,
            estimate_lbf=row.estimate_lbf,
            fill=fill,
            vent=vent,
            fill_opens=run.fill_opens,
            vent_opens=run.vent_opens,
            off_bottom=row.off_bottom,
            cylinder_fraction=cylinder / builder.initial_cylinder_air_kg,
            air_used_g=(builder.initial_cylinder_air_kg - cylinder) * 1e3,
            latency_ms=row.latency_s * 1e3,
            schedule_error_us=row.schedule_error_s * 1e6,
            missed_replies=run.pairing.missed,
            frames_sent=run.sent,
            frames_received=run.received,
            rejected=dict(run.rejected),
            controller_state=status.state.name if status else "?",
            faults=tuple((w.kind, w.end_s) for w in self.faults.active_at(row.t_s)),
        )
