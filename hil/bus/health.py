"""When a bus is broken: errors that keep coming, not one bad frame.

A stray datagram on a udp_multicast group, a glitch on a serial line or one frame a driver cannot
parse raises in python-can's ``recv`` once; the next call works. A bus whose other end is gone (an
slcan pseudo-terminal whose controller died) raises on every call, at once. :class:`ErrorStreak`
tells the two apart for the bench's loop and for ``hil watch``: every error is counted, and the bus
is taken as broken only when errors have kept coming, with nothing good between them, for
:data:`BROKEN_AFTER_S` and at least :data:`BROKEN_AFTER_ERRORS` times. A caller that cannot see
the calls that worked (a listener of python-can's ``Notifier`` sees frames and errors, never a
wait that timed out cleanly) gives ``quiet_s``: errors further apart than that had a working wait
between them, so they are separate bad frames, not a broken bus.

Pure: the caller passes the clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: How long errors must keep coming, with nothing good between them, before a bus is broken.
BROKEN_AFTER_S = 0.5
#: ... and how many of them at least (a dead pseudo-terminal raises thousands a second).
BROKEN_AFTER_ERRORS = 10
#: How long errors must keep coming before a receiver rests between tries (ErrorStreak.spinning).
SPIN_AFTER_S = 0.05


@dataclass(slots=True)
class ErrorStreak:
    """The errors of one direction of one bus (receive or send) since the last good call.

    Attributes:
        after_s: the streak's length in time that makes the bus broken (with ``after_errors``).
        after_errors: the number of errors in a row that makes it broken (with ``after_s``).
        quiet_s: a spell between two errors longer than this ends the streak (None: only
            :meth:`ok` does).
        errors: every error counted, streak or not.
        streak: the errors since the last good call (0 while the bus works).
    """

    after_s: float = BROKEN_AFTER_S
    after_errors: int = BROKEN_AFTER_ERRORS
    quiet_s: float | None = None
    errors: int = 0
    streak: int = 0
    _since_s: float = math.nan
    _last_s: float = math.nan

    def ok(self) -> None:
        """A call that worked (a frame, or a wait that timed out cleanly): the streak ends."""
        self.streak = 0

    def error(self, now_s: float) -> bool:
        """Count one error at ``now_s``; True when the bus is now to be taken as broken."""
        self.errors += 1
        # A quiet spell between two errors is a wait that worked: a broken transport raises at
        # once, every call.
        if self.streak and self.quiet_s is not None and now_s - self._last_s > self.quiet_s:
            self.streak = 0
        if not self.streak:
            self._since_s = now_s
        self.streak += 1
        self._last_s = now_s
        return self.streak >= self.after_errors and now_s - self._since_s >= self.after_s

    @property
    def spinning(self) -> bool:
        """Errors have kept coming for :data:`SPIN_AFTER_S` (``after_errors`` of them at least):
        a transport that raises at once, every call, which a receiver should not spin on. A
        backlog of bad datagrams read in a burst (strays queued before a run) is not: each of
        them is a frame read, and waiting after each put a reply 140 ms late."""
        return self.streak >= self.after_errors and self.broken_for_s >= SPIN_AFTER_S

    @property
    def broken_for_s(self) -> float:
        """How long the current streak has lasted (0 with none)."""
        return self._last_s - self._since_s if self.streak else 0.0
