"""python-can's ``udp_multicast`` made a bus of its own group that stays on this host.

python-can binds its socket to ``0.0.0.0:43113`` (``[::]:43113``), joins the group and sends with
TTL 1. Linux then delivers to that socket every datagram for port 43113: unicast ones, and those
of *every* group any socket on the host joined (``IP_MULTICAST_ALL`` is on by default). Two
benches on two groups hear each other, and a controller on one group answers a bench on another:
a false pass. With TTL 1 the frames also leave the host on the interface the group routes to.

:func:`isolate` replaces python-can's socket, after python-can has made its bus, by one that

- is bound to the group address itself (``GROUP:43113``), so the kernel hands it only datagrams
  sent to that group: no other group, no unicast to the port;
- has ``IP_MULTICAST_ALL`` (``IPV6_MULTICAST_ALL``) off, the same rule said a second way;
- sends with the hop limit asked for: :data:`HOST_ONLY_HOP_LIMIT` (TTL 0) unless the caller or
  python-can's configuration gives ``hop_limit``; a TTL 0 datagram is looped back to this host's
  members and never transmitted;
- has ``IP_MULTICAST_LOOP`` on, so processes of this host hear each other (and the sender
  itself, as python-can's own socket does);
- asks for a receive queue of :data:`RECEIVE_BUFFER_BYTES` (``SO_RCVBUF``; Linux grants at most
  ``net.core.rmem_max`` and doubles it), where Linux's default (208 KiB) holds 256 frames, 32 ms
  of a flooded bus: a receiver that falls behind for longer loses frames (counted, never
  silently: :mod:`hil.bus.drops`).

python-can's socket lives in ``bus._multicast._socket`` (python-can 4.x); if that is not where
it is, the bus is refused rather than used unisolated.
"""

from __future__ import annotations

import socket
import struct
import sys
from typing import Any

import can

from hil.errors import BusError, BusUnavailableError, ConfigError

#: The TTL / hop limit of the bench's multicast frames unless ``hop_limit`` is given: 0, never
#: transmitted, delivered to this host only.
HOST_ONLY_HOP_LIMIT = 0

#: What the ``--bus`` help of ``hil run``, ``watch`` and ``replay`` says about udp_multicast.
BUS_HELP = (
    "udp_multicast binds GROUP:43113 (the group address, not 0.0.0.0), hears that group only "
    "and sends with TTL 0: its frames never leave this host unless hop_limit is set in "
    "python-can's configuration (~/can.conf or CAN_CONFIG)"
)

#: Linux ``IP_MULTICAST_ALL`` (``<linux/in.h>``) and ``IPV6_MULTICAST_ALL`` (``<linux/in6.h>``);
#: the socket module does not export them.
IP_MULTICAST_ALL = getattr(socket, "IP_MULTICAST_ALL", 49)
IPV6_MULTICAST_ALL = getattr(socket, "IPV6_MULTICAST_ALL", 29)

_SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)

#: The receive queue asked for: 8 MiB. With ``net.core.rmem_max`` at 4 MiB (this VM) the kernel
#: grants 8 MiB of accounting, about 10,000 queued frames, 1.2 s of an 8,000 frames/s bus.
RECEIVE_BUFFER_BYTES = 8 * 1024 * 1024


def host_only_by_default(label: str, config: dict[str, Any], kwargs: dict[str, Any]) -> None:
    """Set ``kwargs["hop_limit"]`` to :data:`HOST_ONLY_HOP_LIMIT` unless one was asked for.

    Asking means ``hop_limit`` in the keyword arguments or anywhere python-can reads its
    configuration (``~/can.conf``, ``CAN_CONFIG``): the one way to let frames leave the host.

    Raises:
        ConfigError: the hop limit asked for is not a whole number from 0 to 255.
    """
    if "hop_limit" not in kwargs and "hop_limit" not in config:
        kwargs["hop_limit"] = HOST_ONLY_HOP_LIMIT
        return
    value = kwargs.get("hop_limit", config.get("hop_limit"))
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 255:
        raise ConfigError(f"expected a TTL from 0 (this host only) to 255, got {value!r}",
                          source=label, field="hop_limit")


def isolate(bus: can.BusABC, label: str) -> None:
    """Give ``bus`` (python-can's ``UdpMulticastBus``) a socket that hears only its own group.

    Raises:
        BusUnavailableError: the bus is not built as this module expects (another python-can
            version); the bus is shut down first.
        BusError: the kernel refuses the socket or one of its options; the bus is shut down.
    """
    inner = getattr(bus, "_multicast", None)
    old = getattr(inner, "_socket", None)
    if not isinstance(old, socket.socket) or not hasattr(inner, "timestamp_nanosecond"):
        bus.shutdown()
        raise BusUnavailableError(
            f"{label}: cannot isolate python-can {can.__version__}'s udp_multicast socket (not "
            "at bus._multicast._socket); refusing a bus that would hear every group on this host"
        )
    try:
        new = _group_socket(old.family, inner.group, inner.port, int(inner.hop_limit),
                            timestamps=bool(inner.timestamp_nanosecond))
    except OSError as error:
        bus.shutdown()
        raise BusError(f"{label}: cannot bind a socket to the multicast group: {error}") from None
    inner._socket = new
    old.close()


def _group_socket(
    family: socket.AddressFamily, group: str, port: int, hop_limit: int, *, timestamps: bool
) -> socket.socket:
    """A UDP socket bound to ``group:port``, joined to it, hop-limited, looping back."""
    sock = socket.socket(family, socket.SOCK_DGRAM)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        if hasattr(socket, "SO_REUSEPORT"):
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
        # Capped at net.core.rmem_max without a word: what was granted is SO_RCVBUF's value.
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER_BYTES)
        if timestamps:  # python-can's recv expects exactly the ancillary data it asked for
            sock.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
        group_bytes = socket.inet_pton(family, group)
        if family == socket.AF_INET:
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, hop_limit)
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
            _set_all_groups_off(sock, socket.IPPROTO_IP, IP_MULTICAST_ALL)
            sock.bind((group, port))
            request = group_bytes + struct.pack("@I", socket.INADDR_ANY)
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, request)
        else:
            sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_MULTICAST_HOPS, hop_limit)
            sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_MULTICAST_LOOP, 1)
            _set_all_groups_off(sock, socket.IPPROTO_IPV6, IPV6_MULTICAST_ALL)
            sock.bind((group, port, 0, 0))
            request = group_bytes + struct.pack("@I", 0)
            sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_JOIN_GROUP, request)
    except OSError:
        sock.close()
        raise
    return sock


def _set_all_groups_off(sock: socket.socket, level: int, option: int) -> None:
    try:
        sock.setsockopt(level, option, 0)
    except OSError:
        # Not Linux: no such option, and none needed: there a socket bound to a group address
        # receives only that group's datagrams.
        if sys.platform.startswith("linux"):
            raise

