"""Frames the kernel dropped before this process read them: a receiver that fell behind.

A socket's receive queue is bounded (``SO_RCVBUF``). When a receiver reads slower than frames
arrive (a flooded bus, a host stall), Linux drops what does not fit and counts it in the socket's
``sk_drops``: the counter ``SO_RXQ_OVFL`` reports as ancillary data and ``/proc/net/udp`` shows
in its ``drops`` column. python-can reports none of it: its udp_multicast and SocketCAN ``recv``
ask for exactly one control message (the timestamp) and refuse any other, so ``SO_RXQ_OVFL``
cannot be switched on under them. :func:`receive_drops` reads the same counter with
``getsockopt(SO_MEMINFO)`` instead, which needs nothing of the receive path: one system call,
whenever the caller asks.

Which buses can tell:

- ``udp_multicast`` (the socket :mod:`hil.bus.multicast` binds) and ``socketcan`` (a CAN_RAW
  socket): counted.
- python-can's ``virtual`` bus: its queue is unbounded, nothing is ever dropped; not counted.
- the bench's in-process lock-step bus (:mod:`hil.bus.lockstep`): a queue in the sender's own
  thread, unbounded as well; not counted.
- anything else (slcan, vendor drivers): a serial line or a driver's own queue may lose frames
  the kernel never sees as a socket's drops: not known (None). Such a run says so
  (:meth:`DropCounter.unjudged`: ``bus.receive_dropped_frames`` reported not judged, with why)
  rather than leave the check out, which would read as nothing lost.

Pure Linux: elsewhere every bus is "not known".
"""

from __future__ import annotations

import socket
import struct
import sys

import can

from hil.checks import RECEIVE_DROPPED_CHECK

#: ``SO_MEMINFO`` (``<asm-generic/socket.h>``); the socket module does not export it.
SO_MEMINFO = getattr(socket, "SO_MEMINFO", 55)
#: ``SK_MEMINFO_DROPS`` (``<linux/sock_diag.h>``): the index of ``sk_drops`` in SO_MEMINFO.
_SK_MEMINFO_DROPS = 8
_SK_MEMINFO_RCVBUF = 1


def receive_socket(bus: can.BusABC) -> socket.socket | None:
    """The kernel socket ``bus`` receives on, or None if it has none we know of.

    Looks through the bench's wrappers (a ``FaultBus``'s ``inner``/``bus``) down to python-can's
    bus: ``UdpMulticastBus`` keeps it at ``_multicast._socket``, ``SocketcanBus`` at ``socket``
    (python-can 4.x).
    """
    bus = _innermost(bus)
    name = type(bus).__name__
    if name == "UdpMulticastBus":
        sock = getattr(getattr(bus, "_multicast", None), "_socket", None)
    elif name == "SocketcanBus":
        sock = getattr(bus, "socket", None)
    else:
        return None
    return sock if isinstance(sock, socket.socket) else None


def _meminfo(sock: socket.socket) -> tuple[int, ...] | None:
    if not sys.platform.startswith("linux") or sock.fileno() < 0:
        return None
    try:
        raw = sock.getsockopt(socket.SOL_SOCKET, SO_MEMINFO, 64)
    except OSError:
        return None
    count = len(raw) // 4
    return struct.unpack(f"@{count}I", raw[:count * 4]) if count > _SK_MEMINFO_DROPS else None


def receive_drops(bus: can.BusABC) -> int | None:
    """Frames the kernel has dropped from ``bus``'s receive queue since its socket was made, or
    None where that cannot be known (no socket, not Linux, the bus is closed)."""
    sock = receive_socket(bus)
    info = None if sock is None else _meminfo(sock)
    return None if info is None else info[_SK_MEMINFO_DROPS]


def queued_bytes(bus: can.BusABC) -> int | None:
    """Bytes waiting unread in ``bus``'s receive queue (``sk_rmem_alloc``), or None."""
    sock = receive_socket(bus)
    info = None if sock is None else _meminfo(sock)
    return None if info is None else info[0]


def unread_before(bus: can.BusABC, wall_s: float) -> int:
    """Read what waits in ``bus``'s socket and count the frames the kernel received before
    ``wall_s`` (its timestamps are the wall clock): frames that came in time and were never
    read, lost to the record as surely as dropped ones. Only for a bus with a socket (0
    otherwise); whoever calls it is done receiving."""
    if not queued_bytes(bus):
        return 0
    unread = 0
    try:
        while (msg := bus.recv(0)) is not None and msg.timestamp <= wall_s:
            unread += 1
    except (can.CanError, OSError):
        pass  # a broken bus is its receiver's to report; what was counted stands
    return unread


def receive_buffer_bytes(bus: can.BusABC) -> int | None:
    """The receive queue's size the kernel granted ``bus``'s socket (``SO_RCVBUF``, which Linux
    doubles for its own bookkeeping), or None."""
    sock = receive_socket(bus)
    if sock is None or sock.fileno() < 0:
        return None
    try:
        return sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
    except OSError:
        return None


#: Buses whose receive queue is a Python queue in this process, unbounded: nothing is dropped.
_IN_PROCESS = frozenset({"VirtualBus", "LockstepBus"})


def _innermost(bus: can.BusABC) -> can.BusABC:
    """The python-can bus under the bench's wrappers (a ``FaultBus``'s ``inner``/``bus``)."""
    seen = set()
    while id(bus) not in seen:
        seen.add(id(bus))
        inner = getattr(bus, "inner", None) or getattr(bus, "bus", None)
        if not isinstance(inner, can.BusABC):
            break
        bus = inner
    return bus


def can_lose_silently(bus: can.BusABC) -> bool:
    """Whether ``bus`` could drop frames this module cannot count: False for an in-process bus
    (python-can's virtual bus, the lock-step bus: unbounded queues) and for a socket whose drops
    the kernel counts here, seen through the bench's wrappers; True for anything else (slcan,
    vendor drivers; any bus off Linux)."""
    if type(_innermost(bus)).__name__ in _IN_PROCESS:
        return False
    return receive_drops(bus) is None


def uncounted_why(bus: can.BusABC) -> str | None:
    """Why frames ``bus`` loses cannot be counted (:func:`can_lose_silently`), None where they
    are counted or cannot be lost: what a report says in place of a count."""
    if not can_lose_silently(bus):
        return None
    kind = type(_innermost(bus)).__name__  # python-can's slcanBus, PcanBus: slcan, pcan
    kind = kind[:-3].lower() if kind.endswith("Bus") and len(kind) > 3 else kind
    return (f"this bus ({kind}) cannot tell whether frames were dropped before the bench read "
            "them: a serial line or a driver's own queue may lose frames that no socket counts "
            "(only udp_multicast and SocketCAN on Linux are counted, hil/bus/drops.py), so a "
            "reply, command or heartbeat lost on the way would not show as lost")


class DropCounter:
    """The drops of one bus from the moment it is made: what a run or a watch lost.

    ``start`` is read when made, so frames dropped before (while a stub started, say) are not
    the observation's.
    """

    def __init__(self, bus: can.BusABC):
        self.bus = bus
        self.start = receive_drops(bus)
        # None until a read after the start succeeds: a socket closed or broken before any
        # read says nothing of the run, not "0 dropped".
        self._last: int | None = None

    def unjudged(self) -> dict[str, str]:
        """``{bus.receive_dropped_frames: why}`` for a bus that can lose frames uncounted (for
        ``RunRecord.not_judged``), else empty. Read while the bus is open."""
        if self.start is not None:
            return {}
        why = uncounted_why(self.bus)
        return {} if why is None else {RECEIVE_DROPPED_CHECK: why}

    def read(self) -> int | None:
        """Frames dropped since this counter was made; None where the bus cannot tell, or where
        no read since the start succeeded. After the bus is closed, the last count read."""
        if self.start is None:
            return None
        now = receive_drops(self.bus)
        if now is not None:
            # sk_drops is an unsigned 32-bit counter: wrap, not go negative.
            self._last = (now - self.start) % (1 << 32)
        return self._last
