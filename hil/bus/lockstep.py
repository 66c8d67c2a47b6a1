"""A two-node CAN bus in one thread: the caller's sends step the other node at once.

:class:`LockstepBus` is a ``can.BusABC`` whose one other node is a *stepped node*: an object
with the firmware stub's :class:`~firmware_stub.node.ControllerLogic` interface (``on_message``,
``on_tick``, ``next_deadline``). :meth:`LockstepBus.send` hands the frame's bytes, in a frame of
its own, to the node's ``on_message`` in the sender's thread and queues what the node answers for
the sender's next :meth:`~LockstepBus.recv`; the node's timers (heartbeat, watchdog) run on the
same wall clock, and at the same points, as :class:`~firmware_stub.node.ControllerNode`'s loop
runs them on a thread: before each frame it takes and whenever the sender waits.

For fast (simulated-time) runs: a lock-step bench and a stub on a thread only ever take turns, and
each turn over python-can's virtual bus costs two thread hand-offs and a deep copy per frame. Here
the turns are function calls, and every frame still goes through the codec as bytes.

This module knows nothing of the stub: any object with those three methods can be the node.
What a node does in a turn is defined here once and called by both links (this bus and the stub's
thread loop): :func:`run_timers` (the frames its timers send, and when they next fall due) and
:func:`answer_frame` (its answers to one frame; an exception there logged, counted, served on).
*When* a timer turn is taken is still each link's own: the thread loop takes one before every
receive and leaves it to ``on_tick`` to find nothing due; this bus takes one only once the clock
reaches the node's ``next_deadline`` (less :data:`_EARLY_S`), on a send or while waiting in a
receive. The two agree as long as the node keeps the :class:`SteppedNode` contract, that
``on_tick`` has nothing to send before ``next_deadline``.
"""

from __future__ import annotations

import logging
import math
import time
from collections import deque
from collections.abc import Callable
from typing import Protocol

import can

log = logging.getLogger(__name__)


class SteppedNode(Protocol):
    """What :class:`LockstepBus` steps (``firmware_stub.node.ControllerLogic`` is one)."""

    def on_message(self, msg: can.Message, now: float) -> list[can.Message]:
        """Handle one frame at ``now``; return the frames to send, in order."""

    def on_tick(self, now: float) -> list[can.Message]:
        """Run the timers at ``now``; return the frames to send."""

    def next_deadline(self) -> float:
        """The clock time at which :meth:`on_tick` next has something to do."""


def run_timers(node: SteppedNode, now: float) -> tuple[list[can.Message], float]:
    """A node's timer turn: the frames its timers send at ``now`` (heartbeat, watchdog), and
    when they next fall due. What it raises ends the node.

    Both links call it for their timer turns: :class:`LockstepBus` and
    ``firmware_stub.node.ControllerNode``'s thread loop. When they call it is not shared (see
    the module's docstring): the thread loop on every turn, this bus at the deadline.
    """
    return node.on_tick(now), node.next_deadline()


def answer_frame(node: SteppedNode, msg: can.Message, now: float) -> list[can.Message]:
    """A node's turn for one received frame: its answers, in order. An exception there is a bug
    in the node, not bad input (the node counts bad input itself): it is logged under the
    node's module, counted in the node's ``internal_errors`` (if it counts), and the node serves
    on. The one frame turn of both links, as :func:`run_timers` is their timer turn."""
    try:
        return node.on_message(msg, now)
    except Exception:
        logging.getLogger(type(node).__module__).exception("internal error on frame %s", msg)
        count = getattr(node, "count", None)
        if count is not None:
            count("internal_errors")
        return []


#: Timers are run this much before the node's own deadline, so that a float rounding in
#: ``deadline = last + period`` against ``now - last >= period`` never delays them: the node's
#: ``on_tick`` decides for itself, as it does on every turn of its thread's loop.
_EARLY_S = 1e-6


class LockstepBus(can.BusABC):
    """A bus with the caller on one end and a :class:`SteppedNode` on the other, in one thread.

    Args:
        channel: a name for the link (its ``channel_info`` and the frames' ``channel``).
        clock: the node's clock, ``time.monotonic`` as for the stub on a thread.
        sleep: how a wait with nothing to receive passes (``time.sleep``).
        can_filters: python-can receive filters, applied as ``BusABC.recv`` applies them.

    Not thread-safe: one thread sends and receives (a lock-step bench does).
    """

    #: The sender does not hear its own frames (``hil.bus.hears_own_frames``).
    receive_own_messages = False

    def __init__(
        self,
        channel: str = "lockstep",
        *,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
        can_filters: can.typechecking.CanFilters | None = None,
        **kwargs: object,
    ):
        self.channel = channel
        self.channel_info = f"lock-step link {channel}"
        self.clock = clock
        self._sleep = sleep
        self._node: SteppedNode | None = None
        self._pending: deque[can.Message] = deque()
        self._due = math.inf
        #: Why the node stopped (its timers raised), or None while it runs.
        self.node_error: str | None = None
        super().__init__(channel=channel, can_filters=can_filters, **kwargs)

    def connect(self, node: SteppedNode) -> None:
        """Put ``node`` on the other end of the link."""
        self._node = node
        self._due = node.next_deadline() - _EARLY_S

    @property
    def node(self) -> SteppedNode | None:
        """The node on the other end, None before :meth:`connect` or after it failed."""
        return self._node

    # -- the caller's end ------------------------------------------------------------------

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Deliver ``msg`` to the node now; its answers wait for :meth:`recv`."""
        if self._is_shutdown:
            raise can.CanOperationError(f"{self.channel_info} is shut down")
        node = self._node
        if node is None:
            return  # nobody on the bus: the frame goes unheard, as on an empty virtual bus
        now = self.clock()
        if now >= self._due:  # what fell due since the node's last turn goes out first
            self._tick(now)
            node = self._node
            if node is None:
                return
        # The node gets the frame's bytes in a frame of its own, as a receiving node does: the
        # sender's object (which the bench stamps and logs after the send) is never shared.
        copy = can.Message(
            timestamp=time.time(),
            arbitration_id=msg.arbitration_id,
            is_extended_id=msg.is_extended_id,
            is_remote_frame=msg.is_remote_frame,
            is_error_frame=msg.is_error_frame,
            channel=self.channel,
            dlc=msg.dlc,
            data=bytearray(msg.data),  # its own copy (bytes would be copied twice)
            is_fd=msg.is_fd,
            is_rx=True,
            bitrate_switch=msg.bitrate_switch,
            error_state_indicator=msg.error_state_indicator,
            check=False,
        )
        out = answer_frame(node, copy, now)
        if out:
            self._pending.extend(out)
        self._due = node.next_deadline() - _EARLY_S

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """The node's next frame; with none queued, wait up to ``timeout`` on the node's timers.

        The same contract as ``BusABC.recv`` (filters, ``None`` waits for ever), without its
        per-call overhead on the path a lock-step run takes for every frame.
        """
        now = self.clock()
        if now >= self._due and self._node is not None:
            self._tick(now)
        pending = self._pending
        while pending:
            msg = pending.popleft()
            if self._filters is None or self._matches_filters(msg):
                return self._delivered(msg)
        return self._wait(timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        # For python-can's machinery that calls it directly; recv() does not.
        msg = self.recv(timeout)
        return msg, True

    def shutdown(self) -> None:
        self._pending.clear()
        super().shutdown()

    # -- the node's end --------------------------------------------------------------------

    def _delivered(self, msg: can.Message) -> can.Message:
        # As python-can's virtual bus stamps a delivered frame: arrival time, the link's name.
        msg.timestamp = time.time()
        msg.channel = self.channel
        return msg

    def _tick(self, now: float) -> None:
        try:
            out, due = run_timers(self._node, now)
        except Exception as error:
            # On a thread an exception in the timers ends the node; so it does here.
            log.exception("firmware stub timers failed")
            self.node_error = repr(error)
            self._node = None
            self._due = math.inf
            return
        if out:
            self._pending.extend(out)
        self._due = due - _EARLY_S

    def _wait(self, timeout: float | None) -> can.Message | None:
        """Nothing queued: let the wall clock pass, as a node's thread would, until a timer of
        the node sends something or ``timeout`` is over."""
        clock = self.clock
        end = math.inf if timeout is None else clock() + max(timeout, 0.0)
        pending = self._pending
        while True:
            now = clock()
            if now >= self._due and self._node is not None:
                self._tick(now)
                while pending:
                    msg = pending.popleft()
                    if self._filters is None or self._matches_filters(msg):
                        return self._delivered(msg)
            if now >= end:
                return None
            target = min(end, self._due + _EARLY_S)
            self._sleep(min(target - now, 1.0) if math.isfinite(target) else 1.0)
