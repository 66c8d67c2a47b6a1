"""``hil devices``: the CAN interfaces and serial ports here, each with the ``--bus`` spec to use.

Lists what python-can detects (``can.detect_available_configs()``: SocketCAN devices, vendor
adapters with their drivers installed, ...) and the serial ports pyserial finds
(``serial.tools.list_ports``), marking those that look like slcan USB-CAN adapters (CANable,
USBtin, ...). Whatever is found, the buses that need no hardware are listed too.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import time
from collections.abc import Iterator
from typing import Any

from rich.table import Table

from hil.cli import console as cli_console
from hil.cli.argtypes import seconds

#: USB VID:PID → (what it is, slcan?).
USB_ADAPTERS: dict[tuple[int, int], tuple[str, bool]] = {
    (0x16D0, 0x117E): ("CANable (slcan firmware)", True),
    (0x04D8, 0x000A): ("USBtin", True),
    (0x1D50, 0x606F): ("candleLight / gs_usb: a kernel SocketCAN device, not slcan", False),
}
#: USB vendors whose serial chips slcan adapters are often built on.
USB_SERIAL_VENDORS = {0x0403: "FTDI", 0x0483: "STMicroelectronics", 0x1A86: "WCH",
                      0x10C4: "Silicon Labs"}

NO_HARDWARE = (
    ("virtual:hil", "python-can's in-process bus: the bench and the firmware stub on threads "
     "(`hil run`'s default)"),
    ("slcan-pty", "`hil run` only: the firmware stub as a separate process, on a pseudo-terminal "
     "that speaks slcan (python-can's slcan driver, as with a CANable)"),
    ("udp_multicast:239.74.163.2", "separate processes; use it only inside a private network "
     "namespace holding nothing but loopback (docs/protocol.md)"),
)

_NOTES = {
    "virtual": "in-process only: the threads of one program",
    "socketcan": "Linux SocketCAN device",
    "serial": "python-can's own serial framing, not slcan; for an slcan adapter use slcan:",
    "udp_multicast": "between processes; only inside a private network namespace",
}


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "devices", help="CAN interfaces and serial ports here, with the --bus spec for each",
        description=__doc__)
    parser.add_argument("--timeout", type=seconds, default=5.0, metavar="S",
                        help="python-can's detection timeout, 0 to 3600 s (default 5 s)")
    parser.set_defaults(func=_run)


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """python-can logs a warning for every vendor driver that is not installed: not news here."""
    logging.disable(logging.WARNING)
    try:
        yield
    finally:
        logging.disable(logging.NOTSET)


def spec_of(config: dict[str, Any]) -> str:
    """The ``--bus`` spec of one of python-can's detected configurations."""
    interface = str(config.get("interface", "?"))
    if interface == "virtual":
        return "virtual:NAME"
    channel = config.get("channel")
    spec = f"{interface}:{channel}" if channel not in (None, "") else interface
    bitrate = config.get("bitrate")
    return f"{spec}@{bitrate}" if bitrate else spec


def detected_configs(timeout: float) -> tuple[list[dict[str, Any]], str | None]:
    """python-can's detection, or an empty list and why."""
    import can

    try:
        with _quiet():
            return [dict(c) for c in can.detect_available_configs(timeout=timeout)], None
    except Exception as error:  # a broken vendor driver must not hide the rest
        return [], f"python-can's detection failed: {error}"


def describe_port(port: Any) -> tuple[str, str, str]:
    """(what it is, the spec to try, how likely it is an slcan adapter) for a pyserial port."""
    device = port.device
    vid, pid = getattr(port, "vid", None), getattr(port, "pid", None)
    description = port.description if port.description not in (None, "", "n/a") else ""
    if vid is not None and pid is not None:
        known = USB_ADAPTERS.get((vid, pid))
        ids = f"{vid:04x}:{pid:04x}"
        if known is not None:
            name, slcan = known
            spec = f"slcan:{device}@500000" if slcan else "socketcan:can0"
            return f"{name} ({ids})", spec, "yes" if slcan else "no"
        vendor = USB_SERIAL_VENDORS.get(vid)
        what = " ".join(p for p in (description, f"({ids})") if p)
        if vendor:
            return what, f"slcan:{device}@500000", f"maybe ({vendor} serial chip)"
        return what, f"slcan:{device}@500000", "unknown"
    what = description or "built-in serial port"
    return what, f"slcan:{device}@500000", "unlikely (not USB)"


def _run(args: argparse.Namespace) -> int:
    console = cli_console()
    start = time.perf_counter()
    configs, failure = detected_configs(args.timeout)
    took = time.perf_counter() - start
    if configs:
        table = Table("interface", "--bus", "note",
                      title=f"python-can detects ({took:.1f} s)", title_justify="left")
        table.columns[1].no_wrap = True  # a spec to copy, whole
        for config in configs:
            interface = str(config.get("interface", "?"))
            table.add_row(interface, spec_of(config), _NOTES.get(interface, ""))
        console.print(table)
    else:
        console.print(f"python-can detects no CAN interface here ({took:.1f} s)"
                      + (f": {failure}" if failure else ""), highlight=False)
    try:
        from serial.tools import list_ports

        ports = sorted(list_ports.comports(), key=lambda p: p.device)
    except Exception as error:  # pyserial missing or a platform without port listing
        ports = []
        console.print(f"serial ports cannot be listed here: {error}", highlight=False)
    if ports:
        table = Table("port", "what", "--bus", "slcan adapter?",
                      title="serial ports (pyserial)", title_justify="left")
        for port in ports:
            what, spec, likely = describe_port(port)
            table.add_row(port.device, what, spec, likely)
        console.print(table)
        console.print("slcan's @ is the CAN bit rate (500000 = 500 kbit/s, the bench's); a port "
                      "that is no adapter fails to open with a message.", highlight=False)
    else:
        console.print("no serial ports found: no slcan adapter is plugged in", highlight=False)
    table = Table("--bus", "what", title="work anyway, no hardware needed", title_justify="left")
    for spec, what in NO_HARDWARE:
        table.add_row(spec, what)
    console.print(table)
    console.print("Use one with `hil run --bus SPEC`, `hil watch --bus SPEC` or "
                  "`hil replay LOG --bus SPEC`.", highlight=False)
    return 0
