"""Reply pairing: which LoadCell frame a ValveCmd answers, and when a controller counts as stopped.

The reply contract (docs/protocol.md): the controller answers every LoadCell frame with a
ValveCmd echoing its counter. :class:`ReplyPairing` holds the frames still awaiting their reply
and judges every ValveCmd against them, for the closed loop (the bench's own frames) and for the
bus observer (``hil watch``, ``hil check LOG``: someone else's) alike:

- a ValveCmd echoing a pending counter **answers** it;
- one echoing a counter that already expired is a **late reply** (the sample is a missed reply);
- one echoing a counter nobody waits for is a **counter mismatch**, unless it is a watchdog close
  (Mode WATCHDOG), which echoes the last counter on purpose;
- a pending frame whose reply did not come in time is **missed**. A miss in a window the bench
  itself cut short (it sent the frame, or the one after it, late: a host stall,
  :func:`hil.checks.timing.bench_late`) is **the bench's**, not the controller's: it is counted
  apart (``missed_while_bench_late``, which makes the run inconclusive) and neither counts
  towards nor resets the dead rule. Which it is can only be known when the next frame leaves,
  so a miss is judged then (or at :meth:`ReplyPairing.finish`);
- once the controller's own misses in a row add up to :data:`DEAD_AFTER_S` of sample windows (a
  time, whatever the rate: 10 frames at 10 Hz, 1000 at 1 kHz), or as soon as the caller knows
  the controller is gone (a process that exited), the controller counts as **stopped**,
  recorded once in the builder's ``controller_failures``. Lock-step also stops waiting after
  ``dead_after_missed`` misses in a row, each of which was a whole reply timeout of wall clock.

Provenance (issue 13), written once for both users:

- *Unsolicited commands.* :meth:`ReplyPairing.reply` receives the whole ValveCmd. A Mode WATCHDOG
  command is never a reply: with both valves closed it is the watchdog close the protocol allows
  (``watchdog_closes``); with a valve open it breaks the protocol (a watchdog close closes both
  valves). That one, and any other command answering no frame (a counter already answered, or
  one nobody waits for), is **unsolicited**: counted by kind in the builder's
  ``unsolicited_commands`` (``bus.unsolicited_commands``), and the valve event it made is marked.
  The caller applies it all the same: a valve driver obeys the bus, and the plant is the valves.
- *Foreign frames.* Frames on the bench's own IDs that the bench did not send (a second LoadCell
  sender) are counted by :meth:`ReplyPairing.foreign` (``bus.foreign_frames``); how a frame is
  known to be foreign is the caller's (the bench knows what it sent, a bystander sees a counter
  out of sequence). The dead rule names them: a controller that stops answering among foreign
  LoadCell frames may be answering them.
- *Reply contracts* (the mapping's ``[contract] reply``, issue 10): ``echo`` as above; ``any``:
  the first ValveCmd after a LoadCell answers it, whatever it echoes (a controller that echoes
  no counter; a second one in the same period answers nothing and is unsolicited); ``event``:
  no reply contract at all (real time only): every sample is finished as it is sent, with the
  valves in force, no reply is waited for or missed, and a command is only ever unsolicited as
  a watchdog close with a valve open.
  Where the mapping has no mode signal (``mode`` None), a command closing both valves that
  echoes a counter already answered is taken as that controller's watchdog close.
- *A time-based dead rule.* :meth:`ReplyPairing._check_dead` is the only place the rule lives; it
  is given the sample time of the frame that was judged.
"""

from __future__ import annotations

from collections.abc import Callable

from hil.checks.builder import RecordBuilder
from hil.checks.timing import bench_late
from hil.protocol import WATCHDOG_S, ValveCmd, ValveMode
from hil.trace import TraceRow

#: How long a controller may leave the bench's frames unanswered (its own misses in a row, in
#: sample windows) before it counts as stopped, at any rate: twice its own watchdog, so a
#: controller that is only slow for a moment, or a host that stalled, is not taken for dead,
#: and one that is silent for longer than its watchdog allows is (10 frames at the DBC's 10 Hz,
#: as the rule read when it was a count).
DEAD_AFTER_S = 2 * WATCHDOG_S
#: Lock-step only: consecutive missed replies after which the bench stops waiting. Each of them
#: was a whole reply timeout of wall clock (``hil.runner.loop.REPLY_TIMEOUT_S``), so at any rate
#: this is seconds of silence; in real time the rule is :data:`DEAD_AFTER_S` alone.
DEAD_AFTER_MISSED = 10
#: How many expired counters a late reply is still recognised by (older ones are mismatches).
REMEMBER_EXPIRED = 16
#: How many answered counters a second answer is still recognised by.
REMEMBER_ANSWERED = 16

#: Kinds of unsolicited ValveCmd (``bus.unsolicited_commands``), as report.json names them.
WATCHDOG_VALVE_OPEN = "watchdog_with_a_valve_open"
ANSWERED_ALREADY = "counter_already_answered"
NOT_AWAITED = "counter_not_awaited"
SECOND_IN_PERIOD = "second_command_in_the_period"
#: The reply contracts (``hil.protocol.mapping.REPLY_CONTRACTS``).
CONTRACTS = ("echo", "any", "event")


class ReplyPairing:
    """Pairs replies with the frames they answer, counts what answers nothing, and applies the
    dead-controller rule.

    Args:
        builder: the record the counter mismatches and the controller's failure go into.
        on_missed: called with the row of every frame whose reply did not come, when it expires.
        dead_after_missed: also stopped after this many of its misses in a row (lock-step, where
            each miss waited a whole reply timeout); None: the time rule alone.
        dead_after_s: stopped once its misses in a row add up to this many seconds of sample
            windows (``builder.sample_period_s`` each).
        gone: returns why the controller is gone (a process that exited), or None; asked at
            every missed reply until the controller counts as stopped.
        on_never_answered: called (with what ``gone`` said) instead of recording a failure when
            the rule fires before any frame was answered; the closed loop's fast mode raises
            there, since lock-step cannot run without the reply contract.
        seen_by: appended to the failure's description (e.g. " (seen on the bus)").

    Attributes (read them; only the pairing writes them):
        pending: counter → (sample index, time sent, the sample's row as it reads if no reply
            comes), oldest first: the frames awaiting their reply.
        answered: frames answered.
        missed: frames whose reply did not come (late replies included), whoever's they were.
        missed_while_bench_late: of those, the ones in a window the bench was late for (judged).
        consecutive_missed: the controller's own misses since the last answer (judged).
        late_replies: ValveCmds that came after their frame had expired.
        watchdog_closes: Mode WATCHDOG ValveCmds with both valves closed (allowed, no reply).
        dead: the controller counts as stopped (no more waiting for it).
    """

    def __init__(
        self,
        builder: RecordBuilder,
        on_missed: Callable[[TraceRow], None],
        *,
        dead_after_missed: int | None = None,
        dead_after_s: float = DEAD_AFTER_S,
        gone: Callable[[], str | None] | None = None,
        on_never_answered: Callable[[str | None], None] | None = None,
        seen_by: str = "",
        contract: str = "echo",
    ):
        if contract not in CONTRACTS:
            raise ValueError(f"reply contract must be one of {CONTRACTS}, got {contract!r}")
        self.contract = contract
        #: The counter of the frame the last reply answered.
        self.last_answered: int | None = None
        self.builder = builder
        self.dead_after_missed = dead_after_missed
        self.dead_after_s = dead_after_s
        # Plain tuples: one is made per sample in the real-time loop.
        self.pending: dict[int, tuple[int, float, TraceRow]] = {}
        self.answered = 0
        self.missed = 0
        self.missed_while_bench_late = 0
        self.consecutive_missed = 0
        self.late_replies = 0
        self.watchdog_closes = 0
        self.dead = False
        self._on_missed = on_missed
        self._gone = gone
        self._on_never_answered = on_never_answered
        self._seen_by = seen_by
        self._expired: dict[int, None] = {}  # recently expired counters, oldest first
        self._answered: dict[int, None] = {}  # recently answered counters, oldest first
        # Missed frames not yet judged: whether the bench was late for their window is known
        # when the next frame leaves.
        self._unjudged: list[TraceRow] = []

    @property
    def counter_mismatches(self) -> int:
        """ValveCmds that echoed a counter nobody waited for (not a watchdog close)."""
        return self.builder.counter_mismatches

    def _watchdog_close(self, at_s: float) -> None:
        # Allowed, and no reply; whether anything called for it is the checks' to say
        # (controller.unprompted_watchdog_closes), so its time is kept.
        self.watchdog_closes += 1
        self.builder.watchdog_closes.append(at_s)

    def sent(self, counter: int, row: TraceRow, *, sent_s: float, k: int = 0) -> None:
        """The LoadCell frame with ``counter`` left (or was seen) at ``sent_s`` for sample ``k``;
        ``row`` is its sample as it reads if no reply comes (its ``schedule_error_s`` says how
        late it left, which also says whether the frames missed before it had their window).
        Under the ``event`` contract no reply is awaited: the row is finished at once."""
        if self._unjudged:
            self._judge(row.schedule_error_s)
        if self.contract == "event":
            self._on_missed(row)
            return
        self.pending[counter] = (k, sent_s, row)

    def reply(
        self, frame: ValveCmd, received_s: float, *, event: int | None = None,
        at_s: float | None = None,
    ) -> TraceRow | None:
        """Judge one ValveCmd, received at ``received_s`` (the clock of :meth:`sent`); ``event``
        is the index of the valve event it made in the builder, if it changed the valves;
        ``at_s`` the run time it took effect (``received_s`` if not given), which a watchdog
        close is recorded at.

        Returns the row of the frame it answers, with the reply's estimate, valves and latency
        filled in (that frame no longer pending), or None if it answers nothing: a late reply, a
        watchdog close, or an unsolicited command (counted by kind; a counter nobody waits for
        is also a counter mismatch)."""
        counter = frame.echo_counter
        if frame.mode is ValveMode.WATCHDOG:
            # Never the reply, whatever it echoes: a watchdog close echoes the last counter the
            # controller accepted, which may be the one still pending.
            if frame.fill or frame.vent:
                self._unsolicited(WATCHDOG_VALVE_OPEN, event)
            else:
                self._watchdog_close(received_s if at_s is None else at_s)
            return None
        if self.contract == "event":
            return None  # no reply contract: a command answers nothing and breaks nothing
        if self.contract == "any":
            if not self.pending:  # the frame of this period is answered already
                self._unsolicited(SECOND_IN_PERIOD, event)
                return None
            counter = next(reversed(self.pending))
        pending = self.pending.pop(counter, None)
        if pending is None and frame.mode is None and not (frame.fill or frame.vent) and (
                counter in self._answered):
            # A mapping without a mode signal cannot say WATCHDOG: a command closing both
            # valves and echoing a counter already answered is taken as the watchdog close.
            self._watchdog_close(received_s if at_s is None else at_s)
            return None
        if pending is None:
            if counter in self._expired:
                self.late_replies += 1  # answered after the next frame left: already missed
            else:
                self.builder.counter_mismatches += 1
                self._unsolicited(ANSWERED_ALREADY if counter in self._answered else NOT_AWAITED,
                                  event)
            return None
        self.answered += 1
        self.last_answered = counter
        if self._unjudged:
            # Misses not yet judged (none in the loop's or the observer's order, where the next
            # frame leaves before any reply comes): judged before the answer ends their run.
            self._judge(0.0)
        self.consecutive_missed = 0
        answered = self._answered
        answered[counter] = None
        if len(answered) > REMEMBER_ANSWERED:
            del answered[next(iter(answered))]
        _, sent_s, row = pending
        return row.with_reply(estimate_lbf=frame.estimate_lbf, fill=frame.fill, vent=frame.vent,
                              latency_s=received_s - sent_s)

    def foreign(self, kind: str) -> None:
        """A frame of ``kind`` (``LoadCell``, ``Setpoint``) on the bench's own IDs that the bench
        did not send."""
        foreign = self.builder.foreign_frames
        foreign[kind] = foreign.get(kind, 0) + 1

    def _unsolicited(self, kind: str, event: int | None) -> None:
        unsolicited = self.builder.unsolicited_commands
        unsolicited[kind] = unsolicited.get(kind, 0) + 1
        if event is not None:
            self.builder.unsolicited_events.append(event)

    def expire(self, before_k: int | None = None) -> None:
        """Frames sent for a sample before ``before_k`` (all of them if None) will not be
        answered in time: each is finished as a missed reply, oldest first, then the dead rule
        is applied."""
        if not self.pending:
            return
        for counter, (k, _, row) in list(self.pending.items()):
            if before_k is None or k < before_k:
                del self.pending[counter]
                self._expired[counter] = None
                if len(self._expired) > REMEMBER_EXPIRED:
                    del self._expired[next(iter(self._expired))]
                self.missed += 1
                self._on_missed(row)
                self._unjudged.append(row)

    def finish(self) -> None:
        """No frame follows: every frame still pending is missed, and every miss is judged
        (the last window was the bench's if the bench was late for it, else the
        controller's)."""
        self.expire(None)
        if self._unjudged:
            self._judge(0.0)

    def stop(self) -> bool:
        """The controller counts as stopped from now on, for a reason the caller records (a
        failed bus); returns False if it already was."""
        if self.dead:
            return False
        self.dead = True
        return True

    # -- the dead rule --------------------------------------------------------------------------

    def _judge(self, next_error_s: float) -> None:
        """The frames missed so far, now that the frame after them left ``next_error_s`` late:
        the bench's where it was late for their window, else the controller's."""
        period = self.builder.sample_period_s
        rows, self._unjudged = self._unjudged, []
        for i, row in enumerate(rows):
            after = rows[i + 1].schedule_error_s if i + 1 < len(rows) else next_error_s
            if bench_late(row.schedule_error_s, after, period):
                self.missed_while_bench_late += 1
            else:
                self.consecutive_missed += 1
            self._check_dead(row.t_s)

    def silent_s(self) -> float:
        """How long the controller has left the bench's frames unanswered, in sample windows of
        its own misses in a row (judged)."""
        return self.consecutive_missed * self.builder.sample_period_s

    def _check_dead(self, t_s: float) -> None:
        if self.dead:
            return
        gone = self._gone() if self._gone is not None else None
        # A hair under the limit: ten windows of 0.1 s add up to 0.9999999999999999 s.
        silent = self.silent_s() >= self.dead_after_s * (1 - 1e-9) and self.consecutive_missed
        counted = (self.dead_after_missed is not None
                   and self.consecutive_missed >= self.dead_after_missed)
        if gone is None and not silent and not counted:
            return
        if not self.answered and self._on_never_answered is not None:
            self._on_never_answered(gone)
        self.dead = True
        how = gone or (f"stopped answering: no ValveCmd for {self.consecutive_missed} consecutive "
                       f"LoadCell frames ({self.silent_s():.3g} s){self._seen_by}"
                       + self.foreign_note())
        self.builder.controller_failures.append((t_s, how))

    def foreign_note(self) -> str:
        """What a failure description adds when foreign LoadCell frames were seen, else ''."""
        loadcells = self.builder.foreign_frames.get("LoadCell", 0)
        if not loadcells:
            return ""
        return (f", among {loadcells} LoadCell frames from another sender on the bench's ID "
                "(bus.foreign_frames): a controller rejects the counters out of sequence, or "
                "answers that sender instead")
