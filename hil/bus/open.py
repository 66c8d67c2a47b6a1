"""``parse_bus_spec`` and ``open_bus``: see :mod:`hil.bus` for the spec format."""

from __future__ import annotations

import errno
import re
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import can
import can.interfaces
import can.util

from hil.bus import multicast
from hil.errors import BusError, BusUnavailableError, ConfigError

SPEC_FORMAT = (
    "interface[:channel][@bitrate], e.g. virtual:hil, socketcan:vcan0, "
    "slcan:/dev/ttyACM0@500000, udp_multicast:239.74.163.2, pcan:PCAN_USBBUS1"
)

#: Bench bus spec meaning: start the stub as an slcan adapter on a pty and open that.
SLCAN_PTY = "slcan-pty"
#: Bus specs the bench takes that are not python-can specs to parse: ``virtual`` alone (a fresh
#: channel per run) and :data:`SLCAN_PTY` (the stub's own adapter). Every check of whether a
#: spec is one to parse (``--bus`` in hil run, ``[bus]`` in a bench config, ``--hil-bus``, the
#: bus locks) asks this set. Code that asks something else tests :data:`SLCAN_PTY` by name:
#: starting the stub's adapter (hil.runner.controller, the plugin's fixtures), and whether a
#: spec is a real adapter to probe (hil.pytest_plugin.session: ``virtual:NAME`` is not either).
SPECIAL_BUSES = frozenset({"virtual", SLCAN_PTY})

#: python-can interfaces that open a serial device (pyserial) named by the channel.
SERIAL_INTERFACES = frozenset({"slcan", "serial", "robotell", "seeedstudio"})

VCAN_COMMANDS = (
    "sudo modprobe vcan",
    "sudo ip link add dev {name} type vcan",
    "sudo ip link set up {name}",
)

ALTERNATIVES = (
    "Alternatives that need no kernel CAN:\n"
    "  virtual:hil                   in one process (bench and firmware stub on threads)\n"
    "  slcan-pty                     the stub as a separate process behind an slcan pseudo-\n"
    "                                terminal, as a CANable would be (hil run --bus slcan-pty)\n"
    "  udp_multicast:239.74.163.2    separate processes, only inside a private network namespace\n"
    "                                holding nothing but loopback (see docs/protocol.md)"
)

#: Interfaces that take no bit rate from the spec, and why (a bit rate given is refused, not
#: silently ignored).
NO_BITRATE = {
    "virtual": "is python-can's in-process bus and has no bit rate",
    "udp_multicast": "sends frames as UDP datagrams and has no bit rate",
    "socketcan": "takes the bit rate from the network device (ip link set ... bitrate N)",
}
#: The fastest CAN bit rate there is: CAN FD's data phase (8 Mbit/s), rounded up.
MAX_BITRATE = 10_000_000

_INTERFACE_RE = re.compile(r"[A-Za-z][A-Za-z0-9_\-]*")
_BITRATE_RE = re.compile(r"(\d+(?:\.\d+)?)([kKmM]?)")


class BusSpecError(BusError, ConfigError):
    """A bus spec string is malformed; the message shows the format."""


@dataclass(frozen=True, slots=True)
class BusSpec:
    """A parsed ``interface[:channel][@bitrate]``."""

    interface: str
    channel: str | None = None
    bitrate: int | None = None

    def __str__(self) -> str:
        text = self.interface
        if self.channel is not None:
            text += f":{self.channel}"
        if self.bitrate is not None:
            text += f"@{self.bitrate}"
        return text

    def kwargs(self) -> dict[str, Any]:
        """The ``can.Bus`` keyword arguments of this spec."""
        out: dict[str, Any] = {"interface": self.interface}
        if self.channel is not None:
            out["channel"] = self.channel
        if self.bitrate is not None:
            out["bitrate"] = self.bitrate
        return out


def _malformed(spec: object, why: str) -> BusSpecError:
    return BusSpecError(f"bus spec {spec!r}: {why}; the format is {SPEC_FORMAT}")


def parse_bus_spec(spec: str) -> BusSpec:
    """Parse ``interface[:channel][@bitrate]``; the bit rate may be written 500000, 500k or 1M.

    >>> parse_bus_spec("slcan:/dev/ttyACM0@500k")
    BusSpec(interface='slcan', channel='/dev/ttyACM0', bitrate=500000)
    >>> parse_bus_spec("udp_multicast:ff15:7079:7468:6f6e:6465:6d6f:6d63:6173").channel
    'ff15:7079:7468:6f6e:6465:6d6f:6d63:6173'

    Raises:
        BusSpecError: if the string does not have that shape.
    """
    if not isinstance(spec, str) or not spec.strip():
        raise _malformed(spec, "empty")
    text = spec.strip()
    bitrate = None
    if "@" in text:
        text, _, rate = text.rpartition("@")
        match = _BITRATE_RE.fullmatch(rate)
        if not match:
            raise _malformed(spec, f"bit rate {rate!r} is not a number like 500000, 500k or 1M")
        factor = {"": 1, "k": 1_000, "m": 1_000_000}[match.group(2).lower()]
        value = float(match.group(1)) * factor
        bitrate = round(value) if value <= MAX_BITRATE else MAX_BITRATE + 1  # no inf to round
        if not 0 < bitrate <= MAX_BITRATE:
            raise _malformed(spec, f"the bit rate must be > 0 and <= {MAX_BITRATE:_} bit/s "
                             "(CAN FD's data phase)")
    interface, colon, channel = text.partition(":")
    if not _INTERFACE_RE.fullmatch(interface):
        raise _malformed(spec, f"{interface!r} is not an interface name")
    if colon and not channel:
        raise _malformed(spec, "the channel after ':' is empty")
    if bitrate is not None and interface.lower() in NO_BITRATE:
        raise _malformed(spec, f"{interface.lower()} {NO_BITRATE[interface.lower()]}, so "
                         f"'@{rate}' would be ignored; leave it out")
    return BusSpec(interface=interface.lower(), channel=channel or None, bitrate=bitrate)


def open_bus(spec: str | BusSpec | None = None, **kwargs: Any) -> can.BusABC:
    """Open a CAN bus from a spec, or from python-can's own configuration if ``spec`` is None.

    Keyword arguments go to ``can.Bus`` (and win over the spec). For slcan,
    ``sleep_after_open=0`` is passed unless given: python-can otherwise sleeps 2 s after opening
    the serial port, which neither the stub's pseudo-terminal nor a CANable needs.

    For udp_multicast the socket is bound to the group address, hears no other group and sends
    with TTL 0 (this host only) unless ``hop_limit`` is given here or in python-can's
    configuration: see :mod:`hil.bus.multicast`.

    Raises:
        BusSpecError: the spec is malformed.
        BusUnavailableError: the interface, driver or device does not exist here; the message
            says what does (serial ports, python-can's interface names, how to make vcan0).
    """
    if spec is not None:
        parsed = spec if isinstance(spec, BusSpec) else parse_bus_spec(spec)
        kwargs = {**parsed.kwargs(), **kwargs}
    config = _resolve_config(kwargs)
    interface = config.get("interface")
    channel = config.get("channel")
    label = str(spec) if spec is not None else _label(interface, channel)
    if interface not in can.interfaces.VALID_INTERFACES:
        raise _unknown_interface(label, interface)
    if interface == "slcan":
        kwargs.setdefault("sleep_after_open", 0)
    if interface == "socketcan":
        # Without CAN_RAW_FD_FRAMES the kernel drops FD frames before this socket sees them,
        # so a controller sending them would go uncounted (RejectedLength, docs/protocol.md).
        # Receiving classic frames is unchanged; a classic-only device still opens.
        kwargs.setdefault("fd", True)
    if interface == "udp_multicast":
        multicast.host_only_by_default(label, config, kwargs)
    try:
        bus = can.Bus(**kwargs)
    except (can.CanError, OSError, ValueError, ImportError, NotImplementedError) as error:
        raise _explain(label, interface, channel, error) from error
    if interface == "udp_multicast":
        multicast.isolate(bus, label)
    bus._hil_opened = {
        "interface": interface, "channel": None if channel is None else str(channel),
        "bitrate": kwargs.get("bitrate", config.get("bitrate")),
        "data_bitrate": kwargs.get("data_bitrate", config.get("data_bitrate")),
        "fd": bool(kwargs.get("fd", config.get("fd", False))),
        "options": {k: _plain(v) for k, v in kwargs.items()
                    if k not in ("interface", "channel", "bitrate", "data_bitrate", "fd",
                                 "bustype")},
        "channel_info": str(getattr(bus, "channel_info", "")),
    }
    return bus


def _plain(value: Any) -> Any:
    return value if isinstance(value, str | int | float | bool) or value is None else repr(value)


def opened_as(bus: can.BusABC) -> dict[str, Any]:
    """How ``bus`` was opened: interface, channel, bit rates, FD, the other ``can.Bus``
    keywords and python-can's ``channel_info`` (for ``report.json``: the bus a run was on, not
    "python-can config")."""
    recorded = getattr(bus, "_hil_opened", None)
    if recorded is not None:
        return dict(recorded)
    # A bus opened with can.Bus directly (the in-process virtual bus of a stub thread).
    interface = {"VirtualBus": "virtual"}.get(type(bus).__name__, type(bus).__name__)
    channel = getattr(bus, "channel_id", None) or getattr(bus, "channel", None)
    return {"interface": interface, "channel": None if channel is None else str(channel),
            "bitrate": None, "data_bitrate": None,
            "fd": getattr(bus, "protocol", None) is can.CanProtocol.CAN_FD, "options": {},
            "channel_info": str(getattr(bus, "channel_info", ""))}


def opened_label(bus: can.BusABC) -> str:
    """``interface[:channel][@bitrate]`` of ``bus`` as it was opened (:func:`opened_as`): the
    bit rate it got, whether from the spec, the bench config or python-can's configuration."""
    opened = opened_as(bus)
    return str(BusSpec(str(opened.get("interface")), opened.get("channel"),
                       opened.get("bitrate")))


def hears_own_frames(bus: can.BusABC) -> bool:
    """Whether ``bus`` hands a node the frames it sent itself, as if another node had sent them.

    python-can's udp_multicast always does (the group's datagrams loop back to every member on
    the host, the sender too); virtual and SocketCAN buses do when opened with
    ``receive_own_messages``.
    """
    if type(bus).__name__ == "UdpMulticastBus":
        return True
    return bool(getattr(bus, "receive_own_messages", False))


def _resolve_config(kwargs: dict[str, Any]) -> dict[str, Any]:
    """What python-can will use, to name it in errors and to pick per-interface defaults."""
    given = {k: v for k, v in kwargs.items() if k not in ("config_context", "ignore_config")}
    if kwargs.get("ignore_config"):
        return given
    context = kwargs.get("config_context")
    try:
        return can.util.load_config(config=given, context=context)
    except can.CanInterfaceNotImplementedError:
        interface = _configured_interface(given, context)
        if interface is None:
            raise BusUnavailableError(
                "no CAN bus given and none configured: pass a spec "
                f"({SPEC_FORMAT}), or configure python-can (a [default] section in ~/can.conf "
                "with interface and channel, or the CAN_INTERFACE and CAN_CHANNEL variables)"
            ) from None
        raise _unknown_interface(_label(interface, kwargs.get("channel")), interface) from None


def _configured_interface(given: dict[str, Any], context: str | None) -> str | None:
    """The interface name python-can would find, in its own order of sources, unvalidated."""
    sources = [
        given,
        can.rc,
        can.util.load_environment_config(context),
        can.util.load_environment_config(),
        can.util.load_file_config(None, context or "default"),
        can.util.load_file_config(None),
    ]
    for source in sources:
        name = source.get("interface") or source.get("bustype")
        if name:
            return str(name)
    return None


def _label(interface: object, channel: object) -> str:
    return f"{interface}:{channel}" if channel is not None else str(interface)


def _unknown_interface(label: str, interface: object) -> BusUnavailableError:
    names = ", ".join(sorted(can.interfaces.VALID_INTERFACES))
    return BusUnavailableError(
        f"{label}: python-can has no interface {interface!r}; it knows: {names}"
    )


def _causes(error: BaseException) -> Iterator[BaseException]:
    seen = set()
    while error is not None and id(error) not in seen:
        seen.add(id(error))
        yield error
        error = error.__cause__ or error.__context__


def _errno_of(error: BaseException) -> int | None:
    for cause in _causes(error):
        if isinstance(cause, OSError) and cause.errno is not None:
            return cause.errno
        number = getattr(cause, "errno", None)  # pyserial's SerialException(errno, text)
        if isinstance(number, int):
            return number
    return None


def vcan_help(channel: str | None, *, kernel_has_can: bool = True) -> str:
    """What to do without the SocketCAN device: the commands that make a vcan device where the
    kernel has CAN, ``make test-vcan`` (a guest kernel that has) where it has not, and the
    buses that need no kernel CAN at all."""
    name = channel if channel and channel.startswith("vcan") else "vcan0"
    if not kernel_has_can:
        return ("modprobe cannot help: this kernel was built without CAN. `make test-vcan` runs "
                "the vcan tests in a guest kernel that has it (docs/testing.md); a real adapter "
                f"needs a machine whose kernel has SocketCAN (docs/real-board.md).\n{ALTERNATIVES}")
    commands = "\n".join(f"    {line.format(name=name)}" for line in VCAN_COMMANDS)
    return (f"To create a virtual CAN device (root, vcan kernel module):\n{commands}\n"
            f"A real adapter: docs/real-board.md (ip link set can0 up type can bitrate 500000).\n"
            f"{ALTERNATIVES}")


def serial_ports_help() -> str:
    """The serial ports pyserial finds here."""
    from serial.tools import list_ports

    ports = sorted(list_ports.comports(), key=lambda p: p.device)
    if not ports:
        found = "pyserial finds no serial ports on this machine"
    else:
        named = [
            f"{p.device} ({p.description})" if p.description not in (None, "", "n/a") else p.device
            for p in ports
        ]
        found = "serial ports here: " + ", ".join(named)
    return (
        f"{found}. To stand in for an adapter, `firmware-stub --slcan-pty` prints the path of a "
        "pseudo-terminal that speaks slcan."
    )


def _explain(label: str, interface: str, channel: object, error: Exception) -> BusError:
    number = _errno_of(error)
    if interface == "socketcan" and number == errno.EAFNOSUPPORT:
        return BusUnavailableError(
            f"{label}: this kernel has no SocketCAN (AF_CAN: [Errno 97] address family not "
            f"supported).\n{vcan_help(str(channel) if channel else None, kernel_has_can=False)}"
        )
    if interface == "socketcan" and number == errno.ENODEV:
        return BusUnavailableError(
            f"{label}: no CAN network device named {channel!s} ([Errno 19] no such device).\n"
            f"{vcan_help(str(channel) if channel else None)}"
        )
    if interface in SERIAL_INTERFACES and number in (errno.ENOENT, errno.ENXIO, errno.ENODEV):
        return BusUnavailableError(f"{label}: no serial device {channel!s}; {serial_ports_help()}")
    if interface == "udp_multicast" and "msgpack" in str(error):
        return BusUnavailableError(
            f"{label}: python-can's udp_multicast needs msgpack: "
            "pip install 'python-can[multicast]'"
        )
    return BusUnavailableError(f"{label}: cannot open the bus: {error}")
