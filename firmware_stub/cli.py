"""``firmware-stub``: the stand-in VBS controller as a separate process on a CAN bus.

    firmware-stub --bus virtual:hil --controller kf --deadband 1.25
    firmware-stub --slcan-pty --controller ma --deadband 5     # prints: slcan device: /dev/pts/N
    firmware-stub --bus udp_multicast:239.74.163.2 ...        # only in a private netns
    firmware-stub --dbc fixtures/vbs-alt.dbc --mapping fixtures/vbs-alt.toml --bus virtual:x

With ``--slcan-pty`` the first line on stdout is ``slcan device: PATH`` (flushed), for a parent
process to read; open it with ``slcan:PATH``. Every run then prints ``firmware-stub ready``
once it serves the bus. Logs go to stderr. SIGINT and SIGTERM stop it cleanly (exit 0); bad
options (a DBC or mapping that does not load among them) exit 2 and a bus that cannot be
opened exits 1, each with a one-line reason.

``--parent PID`` ties the stub's life to the process that started it (the bench does so): a stub
that outlived its bench would answer the next run's LoadCell frames and make a run with no
controller of its own pass. On Linux the kernel kills the stub the moment PID dies
(``PR_SET_PDEATHSIG``); on every OS the stub also stops when its standard input, a pipe the
parent holds open, reaches end of file, which a dying process's pipe does at once.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import math
import os
import signal
import sys
import threading
from collections.abc import Callable, Sequence

from firmware_stub.controllers import (
    DEFAULT_FILL_RATE_LBF_PER_S,
    DEFAULT_VENT_RATE_LBF_PER_S,
    PAPER_Q_LBF2,
    PAPER_R_LBF2,
)
from firmware_stub.node import DEFAULT_DEADBAND_LBF, HEARTBEAT_S, WATCHDOG_S, ControllerNode
from hil.errors import HilError

PROG = "firmware-stub"
EXIT_OK, EXIT_ERROR, EXIT_USAGE = 0, 1, 2


def _number(minimum: float, *, strict: bool = False, kind: type = float):
    def parse(text: str) -> float:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a {kind.__name__}: {text!r}") from None
        if not math.isfinite(value) or value < minimum or (strict and value == minimum):
            bound = f"> {minimum:g}" if strict else f">= {minimum:g}"
            raise argparse.ArgumentTypeError(f"must be {bound}, got {text}")
        return value

    return parse


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Stand-in VBS controller (moving average or Kalman filter + bang-bang) "
        "on a CAN bus; knows only the DBC and its mapping (default fixtures/vbs.dbc).",
    )
    where = parser.add_mutually_exclusive_group()
    where.add_argument(
        "--bus",
        metavar="SPEC",
        help="interface[:channel][@bitrate], e.g. virtual:hil, socketcan:vcan0, "
        "udp_multicast:239.74.163.2; default: python-can's own configuration "
        "(~/can.conf, CAN_INTERFACE/CAN_CHANNEL)",
    )
    where.add_argument(
        "--slcan-pty",
        action="store_true",
        help="present the stub as an slcan USB-CAN adapter on a new pseudo-terminal and print "
        "its path ('slcan device: /dev/pts/N')",
    )
    parser.add_argument("--controller", choices=["ma", "kf"], default="kf", help="(default: kf)")
    parser.add_argument(
        "--dbc", metavar="FILE", default=None,
        help="the DBC to speak (default: fixtures/vbs.dbc)",
    )
    parser.add_argument(
        "--mapping", metavar="FILE", default=None,
        help="the TOML mapping of the bench's roles onto the DBC's signals "
        "(default: fixtures/vbs.toml; docs/protocol.md)",
    )
    parser.add_argument(
        "--deadband",
        type=_number(0.0),
        default=DEFAULT_DEADBAND_LBF,
        metavar="LBF",
        help=f"deadband until a Setpoint frame brings one (default: {DEFAULT_DEADBAND_LBF:g})",
    )
    parser.add_argument(
        "--setpoint",
        type=_number(-math.inf),
        default=None,
        metavar="LBF",
        help="setpoint until a Setpoint frame brings one (default: none, valves held closed)",
    )
    parser.add_argument("--ma-window", type=_number(1, kind=int), default=20, metavar="N")
    parser.add_argument("--kf-q", type=_number(0.0), default=PAPER_Q_LBF2, metavar="LBF2")
    parser.add_argument(
        "--kf-r", type=_number(0.0, strict=True), default=PAPER_R_LBF2, metavar="LBF2"
    )
    parser.add_argument(
        "--kf-fill-rate",
        type=_number(0.0),
        default=DEFAULT_FILL_RATE_LBF_PER_S,
        metavar="LBF_PER_S",
        help="Kalman model: force change per second of open fill valve "
        f"(default: {DEFAULT_FILL_RATE_LBF_PER_S:.1f})",
    )
    parser.add_argument(
        "--kf-vent-rate",
        type=_number(0.0),
        default=DEFAULT_VENT_RATE_LBF_PER_S,
        metavar="LBF_PER_S",
        help="Kalman model: force change per second of open vent valve "
        f"(default: {DEFAULT_VENT_RATE_LBF_PER_S:.1f})",
    )
    parser.add_argument(
        "--sample-period", type=_number(0.0, strict=True), default=None, metavar="S",
        help="LoadCell period the estimator steps by (default: the DBC's cycle, 0.1 s)",
    )
    parser.add_argument(
        "--watchdog", type=_number(0.0, strict=True), default=WATCHDOG_S, metavar="S"
    )
    parser.add_argument(
        "--heartbeat", type=_number(0.0, strict=True), default=HEARTBEAT_S, metavar="S"
    )
    parser.add_argument(
        "--log-level", choices=["debug", "info", "warning", "error"], default="warning"
    )
    parser.add_argument(
        "--parent", type=_number(1, kind=int), default=None, metavar="PID",
        help="die with process PID, which started the stub with a pipe on its standard input "
        "(the bench does this): exit when PID is gone or the pipe closes",
    )
    return parser


PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


def die_with_parent(parent_pid: int) -> bool:
    """Have the kernel SIGKILL this process when ``parent_pid``, its parent, dies (Linux).

    Returns False if the parent is already gone (then this process must exit by itself): the
    request only covers a death after it, so the parent is checked once it is in place.
    """
    if sys.platform.startswith("linux"):
        import ctypes

        with contextlib.suppress(OSError, AttributeError):
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    return os.getppid() == parent_pid


def watch_stdin(on_eof: Callable[[], None]) -> threading.Thread:
    """Call ``on_eof`` when standard input reaches end of file (the parent's end closed)."""

    def main() -> None:
        with contextlib.suppress(OSError, ValueError):
            while os.read(sys.stdin.fileno(), 4096):
                pass
        on_eof()

    thread = threading.Thread(target=main, name="parent-pipe", daemon=True)
    thread.start()
    return thread


def _open(args: argparse.Namespace):
    if args.slcan_pty:
        from firmware_stub.slcan_device import SlcanPtyBus

        bus = SlcanPtyBus()
        print(f"slcan device: {bus.device_path}", flush=True)
        return bus
    from hil.bus import open_bus

    return open_bus(args.bus)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``firmware-stub`` console script and ``python -m firmware_stub``."""
    args = build_parser().parse_args(argv)
    logging.basicConfig(
        level=args.log_level.upper(), format=f"{PROG}: %(levelname)s %(name)s: %(message)s"
    )
    if args.parent is not None and not die_with_parent(args.parent):
        print(f"{PROG}: error: parent process {args.parent} is gone; not starting",
              file=sys.stderr)
        return EXIT_ERROR
    from hil.protocol import load_codec

    try:
        codec = load_codec(args.dbc, args.mapping)
    except HilError as error:
        print(f"{PROG}: error: {error}", file=sys.stderr)
        return EXIT_USAGE
    try:
        bus = _open(args)
    except HilError as error:
        print(f"{PROG}: error: {error}", file=sys.stderr)
        return EXIT_ERROR
    try:
        node = ControllerNode(
            bus,
            controller=args.controller,
            deadband_lbf=args.deadband,
            setpoint_lbf=args.setpoint,
            ma_window=args.ma_window,
            kf_q=args.kf_q,
            kf_r=args.kf_r,
            kf_fill_rate_lbf_per_s=args.kf_fill_rate,
            kf_vent_rate_lbf_per_s=args.kf_vent_rate,
            watchdog_s=args.watchdog,
            heartbeat_s=args.heartbeat,
            sample_period_s=args.sample_period,
            codec=codec,
        )

        def _stop(signum: int, _frame: object) -> None:
            node.stop()

        previous = {sig: signal.signal(sig, _stop) for sig in (signal.SIGINT, signal.SIGTERM)}
        if args.parent is not None:
            watch_stdin(node.stop)
        print(f"{PROG} ready: {args.controller} controller on {bus.channel_info}", flush=True)
        try:
            node.run()
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)
        stats = node.stats()
        logging.getLogger(PROG).info("stopped: %s", stats)
        return EXIT_OK
    except HilError as error:
        print(f"{PROG}: error: {error}", file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:  # a second Ctrl-C during shutdown
        return 130
    finally:
        bus.shutdown()


if __name__ == "__main__":
    sys.exit(main())
