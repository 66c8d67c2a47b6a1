"""``hil watch``: the dashboard for a bus someone else drives.

Like ``cantools monitor``, but with the bench's checks: every frame is decoded with the DBC, each
LoadCell paired with the ValveCmd that echoes its counter, the setpoint taken from Setpoint frames
and the heartbeats from ControllerStatus. The bus carries the measured force and the controller's
estimate, not the plant's true force or its air: the stability, gas and off-bottom checks are shown
as not judged (a ``hil run`` judges them; its bench knows the plant).

Ends with ``q``, Ctrl-C or ``--duration``, then prints the checks. A frame the bus cannot deliver
(a stray datagram on a udp_multicast group) is counted as a bus error and the watch goes on; a bus
that stays broken, or a receiver that stops for any reason, ends the watch at once, and its verdict
is never a pass. Exit codes: 0 every judged check passed, 1 one failed, 2 inconclusive (the
receiver stopped) or nothing to judge, 3 usage or setup error.
"""

from __future__ import annotations

import argparse
import contextlib
import threading
import time
from pathlib import Path

import can
from rich.console import Console

from hil.bus import multicast, open_bus
from hil.bus.drops import queued_bytes, unread_before
from hil.bus.open import opened_label
from hil.checks import Verdict, verdict
from hil.cli import console as cli_console
from hil.cli import exit_code
from hil.cli.argtypes import add_limit_argument, duration_s, limits_from
from hil.cli.check import print_checks
from hil.cli.config import bench_from_args
from hil.errors import ConfigError
from hil.files import check_bus_log_name
from hil.observer import BusObserver
from hil.protocol import load_codec
from hil.recorded import judge_record

#: How long a stopped watch may go on reading what reached its socket before the stop.
CATCH_UP_S = 10.0


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "watch", help="live dashboard and checks for a bus someone else drives",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--bus", metavar="SPEC",
                        help="interface:channel[@bitrate], e.g. socketcan:can0, "
                        "slcan:/dev/ttyACM0@500000, udp_multicast:239.74.163.2 "
                        "(default: the bench config's, else python-can's configuration); "
                        "`hil devices` lists them. "
                        + multicast.BUS_HELP)
    parser.add_argument("--duration", type=duration_s, metavar="S",
                        help="stop after S seconds (default: until q or Ctrl-C)")
    parser.add_argument("--log", type=Path, metavar="FILE",
                        help="also record what is seen (the suffix picks python-can's writer); "
                        "`hil check FILE` judges it again later")
    add_limit_argument(parser)
    parser.add_argument("--dbc", metavar="FILE",
                        help="the DBC the bus speaks (default: the bench config's, else "
                        "fixtures/vbs.dbc)")
    parser.add_argument("--mapping", metavar="FILE",
                        help="the mapping of the bench's roles onto --dbc (docs/protocol.md)")
    parser.add_argument("--no-dashboard", dest="dashboard", action="store_false", default=True,
                        help="plain lines every few seconds instead of the live dashboard")
    parser.set_defaults(func=_run)


class _Lines:
    """Plain progress lines (a pipe, CI)."""

    def __init__(self, console: Console, period_s: float = 5.0):
        self.console = console
        self.period_s = period_s
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def attach(self, observer: BusObserver) -> None:
        self._thread = threading.Thread(target=self._main, args=(observer,), daemon=True)
        self._thread.start()

    def _main(self, observer: BusObserver) -> None:
        while not self._stop.wait(self.period_s):
            s = observer.snapshot()
            self.console.print(
                f"t={s.t_s:7.1f}s  frames {observer.frames}  setpoint {s.setpoint_lbf:6.2f}"
                f"±{s.deadband_lbf:g}  measured {s.force_measured_lbf:6.2f}  estimate "
                f"{s.estimate_lbf:6.2f} lbf  fill {s.fill_opens} vent {s.vent_opens} opens  "
                f"missed {s.missed_replies}  controller {s.controller_state}"
                + _dropped_so_far(observer), highlight=False)

    def close(self) -> None:
        self._stop.set()
        if self._thread:
            self._thread.join(timeout=1)


def _run(args: argparse.Namespace) -> int:
    console = cli_console()
    limits_from(args.limit)  # a --limit naming no check: exit 3 before the bus opens
    bench = bench_from_args(args)
    # The protocol before the bus opens: a mapping that does not fit its DBC is one line.
    codec = load_codec(bench.value("dbc"), bench.value("mapping"))
    limits = bench.limits
    bus_spec = bench.value("bus")
    if args.log:  # found before the bus opens: a log python-can cannot write, or no folder
        check_bus_log_name(args.log.name)
        if not args.log.parent.is_dir():
            raise ConfigError("no such folder; expected an existing folder for the log",
                              source=str(args.log.parent), field="--log")
    bus = open_bus(bus_spec, **bench.bus_kwargs())
    spec = opened_label(bus)  # with the bit rate it was opened at, wherever that came from
    observer = BusObserver(codec, description=spec)
    observer.limits = limits
    observer.count_drops(bus)  # from before the first frame: a frame lost is never silent
    listeners: list[can.Listener] = [observer]
    try:
        logger = can.Logger(str(args.log)) if args.log else None
    except (OSError, ValueError, ImportError) as error:
        bus.shutdown()
        raise ConfigError(f"cannot write the log: {error}", source=str(args.log)) from None
    if logger is not None:
        listeners.append(logger)
    stop = threading.Event()
    view = None
    if args.dashboard and console.is_terminal:
        from hil.dashboard import Dashboard

        view = Dashboard(console, on_quit=stop.set)
    else:
        view = _Lines(console)
        console.print(f"hil watch: {spec} (Ctrl-C stops)", highlight=False)
    notifier = can.Notifier(bus, listeners, timeout=0.1)
    deadline = time.monotonic() + args.duration if args.duration else None
    stopped = None
    try:
        view.attach(observer)
        while not stop.wait(0.1):
            if deadline is not None and time.monotonic() >= deadline:
                break
            stopped = observer.receiver_failed or _receiver_gone(notifier, observer)
            if stopped:
                break
    except KeyboardInterrupt:
        pass
    finally:
        stop_wall = time.time()
        if not (stopped or observer.receiver_failed):
            with contextlib.suppress(KeyboardInterrupt):  # a second Ctrl-C: stop now
                _catch_up(observer, bus, stop_wall)
        view.close()
        notifier.stop()  # stops the listeners too: the log is complete
        observer.unread_at_stop = unread_before(bus, stop_wall)
        observer.close_drops()  # while the socket is still open
        # A bus whose other end has gone (a closed pty) fails to say goodbye: nothing to do.
        with contextlib.suppress(can.CanError, OSError):
            bus.shutdown()
    # The receiver may have stopped in the watch's last moment, or before a Ctrl-C.
    stopped = stopped or observer.receiver_failed
    observer.finish()
    console.print(f"hil watch: {observer.frames} frames in {observer.elapsed_s():.1f} s on "
                  f"{spec}" + (f", recorded in {args.log}" if args.log else ""), highlight=False)
    if observer.rejected:  # a stray datagram, a bad frame: counted, and the watch went on
        console.print("hil watch: rejected " + ", ".join(
            f"{kind}: {n}" for kind, n in sorted(observer.rejected.items())), highlight=False)
    dropped = observer.receive_dropped
    if dropped:
        unread = observer.unread_at_stop
        how = (f"{dropped - unread} by the kernel from this watch's full receive queue"
               + (f", {unread} still queued when it stopped" if unread else ""))
        console.print(f"[yellow]hil watch: {dropped} frames were dropped[/] unread ({how}): the "
                      "watch fell behind the bus; they are not in what was judged"
                      + (f" nor in {args.log}" if args.log else "") + ", so the watch cannot "
                      "pass (docs/performance.md, Capture under flood)", highlight=False)
    if stopped:
        console.print(f"[yellow]hil watch: the receiver stopped[/]: {stopped}; what came after "
                      "was not seen, so the watch cannot pass", highlight=False)
    if not observer.builder.rows:
        console.print("[yellow]nothing to judge[/]: no LoadCell frame with a known setpoint was "
                      "seen", highlight=False)
        return 2
    measurements = judge_record(observer.record(), limits, rejected=observer.rejected,
                                receive_dropped=dropped, has_true_force=False)
    outcome = verdict(measurements)
    if stopped and outcome is Verdict.PASS:
        # What was seen passed, but not all of what happened was seen.
        outcome = Verdict.INCONCLUSIVE
    print_checks(console, measurements, outcome, show_estimate=True)
    return exit_code(outcome)


def _catch_up(observer: BusObserver, bus: can.BusABC, stop_wall: float) -> None:
    """Let the receive thread read what reached the socket before ``stop_wall`` (a watch that
    fell behind has up to a second of frames queued), for at most :data:`CATCH_UP_S`."""
    give_up = time.monotonic() + CATCH_UP_S
    while (observer.last_stamp < stop_wall and (queued_bytes(bus) or 0) > 0
           and observer.receiver_failed is None and time.monotonic() < give_up):
        time.sleep(0.01)


def _dropped_so_far(observer: BusObserver) -> str:
    dropped = observer.receive_dropped
    return f"  DROPPED {dropped} frames unread" if dropped else ""


def _receiver_gone(notifier: can.Notifier, observer: BusObserver) -> str | None:
    """Why python-can's receive thread has ended while the watch still runs, or None.

    The observer handles every error (``on_error``), so the thread should never end; if it does
    anyway (an error python-can does not pass to listeners), the watch must not pass on the
    frames it saw before. ``_readers`` is the Notifier's list of its threads (python-can 4.x).
    """
    threads = [r for r in getattr(notifier, "_readers", ()) if isinstance(r, threading.Thread)]
    if any(not thread.is_alive() for thread in threads):
        error = notifier.exception
        return (f"python-can's receive thread ended at {observer.elapsed_s():.1f} s"
                + (f": {type(error).__name__}: {error}" if error is not None else ""))
    return None
