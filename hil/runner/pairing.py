"""Reply pairing: which LoadCell frame a ValveCmd answers, and when a controller counts as stopped.

The reply contract (docs/protocol.md): the controller answers every LoadCell frame with a
ValveCmd echoing its counter. :class:`ReplyPairing` holds the frames still awaiting their reply
and judges every ValveCmd against them, for the closed loop (the bench's own frames) and for the
bus observer (``hil watch``, ``hil check LOG``: someone else's) alike:

- a ValveCmd echoing a pending counter **answers** it;
- one echoing a counter that already expired is a **late reply** (the sample is a missed reply);
- one echoing a counter nobody waits for is a **counter mismatch**, unless it is a watchdog close
  (Mode WATCHDOG), which echoes the last counter on purpose;
- a pending frame whose reply did not come in time is **missed**; after
  :data:`DEAD_AFTER_MISSED` consecutive misses, or as soon as the caller knows the controller is
  gone (a process that exited), the controller counts as **stopped**, recorded once in the
  builder's ``controller_failures``.

Where the no-false-pass work (issue 13) goes, so that it is written once for both users:

- *Frame provenance.* :meth:`ReplyPairing.reply` receives the whole ValveCmd: a command that
  answers nothing (forged, unsolicited, Mode WATCHDOG with a valve open) is classified there, with
  its own count beside ``late_replies`` and ``counter_mismatches``. :meth:`ReplyPairing.sent` is
  called for every LoadCell frame the bench sent or the observer saw: a second LoadCell sender on
  the bench's ID shows as a counter sent twice, or out of sequence, there.
- *A time-based dead rule.* :meth:`ReplyPairing._check_dead` is the only place the rule lives; it
  is given the sample time of the frame that just expired, so "no answer for X s" is a comparison
  with the sample time of the last answered frame, which :meth:`ReplyPairing.reply` would keep.
"""

from __future__ import annotations

from collections.abc import Callable

from hil.checks.builder import RecordBuilder
from hil.protocol import ValveCmd, ValveMode
from hil.trace import TraceRow

#: Consecutive LoadCell frames without their ValveCmd after which the controller counts as
#: stopped (the bench's rule, and the observer's).
DEAD_AFTER_MISSED = 10
#: How many expired counters a late reply is still recognised by (older ones are mismatches).
REMEMBER_EXPIRED = 16


class ReplyPairing:
    """Pairs replies with the frames they answer, counts what answers nothing, and applies the
    dead-controller rule.

    Args:
        builder: the record the counter mismatches and the controller's failure go into.
        on_missed: called with the row of every frame whose reply did not come, when it expires.
        dead_after_missed: consecutive missed replies after which the controller is stopped.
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
        missed: frames whose reply did not come (late replies included).
        consecutive_missed: missed since the last answer.
        late_replies: ValveCmds that came after their frame had expired.
        dead: the controller counts as stopped (no more waiting for it).
    """

    def __init__(
        self,
        builder: RecordBuilder,
        on_missed: Callable[[TraceRow], None],
        *,
        dead_after_missed: int = DEAD_AFTER_MISSED,
        gone: Callable[[], str | None] | None = None,
        on_never_answered: Callable[[str | None], None] | None = None,
        seen_by: str = "",
    ):
        self.builder = builder
        self.dead_after_missed = dead_after_missed
        # Plain tuples: one is made per sample in the real-time loop.
        self.pending: dict[int, tuple[int, float, TraceRow]] = {}
        self.answered = 0
        self.missed = 0
        self.consecutive_missed = 0
        self.late_replies = 0
        self.dead = False
        self._on_missed = on_missed
        self._gone = gone
        self._on_never_answered = on_never_answered
        self._seen_by = seen_by
        self._expired: dict[int, None] = {}  # recently expired counters, oldest first

    @property
    def counter_mismatches(self) -> int:
        """ValveCmds that echoed a counter nobody waited for (not a watchdog close)."""
        return self.builder.counter_mismatches

    def sent(self, counter: int, row: TraceRow, *, sent_s: float, k: int = 0) -> None:
        """The LoadCell frame with ``counter`` left (or was seen) at ``sent_s`` for sample ``k``;
        ``row`` is its sample as it reads if no reply comes."""
        self.pending[counter] = (k, sent_s, row)

    def reply(self, frame: ValveCmd, received_s: float) -> TraceRow | None:
        """Judge one ValveCmd, received at ``received_s`` (the clock of :meth:`sent`).

        Returns the row of the frame it answers, with the reply's estimate, valves and latency
        filled in (that frame no longer pending), or None if it answers nothing (counted as a
        late reply or a counter mismatch)."""
        pending = self.pending.pop(frame.echo_counter, None)
        if pending is None:
            if frame.echo_counter in self._expired:
                self.late_replies += 1  # answered after the next frame left: already missed
            elif frame.mode is not ValveMode.WATCHDOG:  # a watchdog close echoes on purpose
                self.builder.counter_mismatches += 1
            return None
        self.answered += 1
        self.consecutive_missed = 0
        _, sent_s, row = pending
        return row.with_reply(estimate_lbf=frame.estimate_lbf, fill=frame.fill, vent=frame.vent,
                              latency_s=received_s - sent_s)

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
                self.consecutive_missed += 1
                self._on_missed(row)
                self._check_dead(row.t_s)

    def stop(self) -> bool:
        """The controller counts as stopped from now on, for a reason the caller records (a
        failed bus); returns False if it already was."""
        if self.dead:
            return False
        self.dead = True
        return True

    # -- the dead rule --------------------------------------------------------------------------

    def _check_dead(self, t_s: float) -> None:
        if self.dead:
            return
        gone = self._gone() if self._gone is not None else None
        if gone is None and self.consecutive_missed < self.dead_after_missed:
            return
        if not self.answered and self._on_never_answered is not None:
            self._on_never_answered(gone)
        self.dead = True
        how = gone or (f"stopped answering: no ValveCmd for {self.consecutive_missed} consecutive "
                       f"LoadCell frames{self._seen_by}")
        self.builder.controller_failures.append((t_s, how))
