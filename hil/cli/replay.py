"""``hil replay LOG``: play a recorded bus log onto a bus.

Any format python-can reads (.blf, .asc, .log, .csv, .trc, .db; .mf4 with the mf4 extra). By
default in real time, with the recorded spacing kept the way the bench keeps its own schedule
(absolute deadlines, sleep then spin, SCHED_FIFO where the OS grants it), so that ``hil watch``
judges the controller and not the replayer; ``--fast`` sends the frames back to back.
``--frames LoadCell,Setpoint`` plays only the bench's side of a recorded run, so a controller on
the bus answers a recorded load cell; watch it with ``hil watch`` on the same bus.

Exit codes: 0 every frame sent, 1 some frames could not be sent, 3 usage or setup error,
130 stopped with Ctrl-C.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import threading
from pathlib import Path

import can

from hil.bus import multicast, open_bus
from hil.bus.open import opened_label
from hil.checks.measurement import format_figure as fmt_value
from hil.cli import console as cli_console
from hil.cli.argtypes import seconds
from hil.cli.config import bench_from_args
from hil.errors import ConfigError
from hil.replay import count_frames, frame_ids, replay


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "replay", help="play a recorded bus log onto a bus (real time or fast)",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("log", type=Path, metavar="LOG", help="the bus log to play")
    parser.add_argument("--bus", metavar="SPEC",
                        help="interface:channel[@bitrate], e.g. socketcan:vcan0, "
                        "slcan:/dev/ttyACM0@500000, udp_multicast:239.74.163.2 "
                        "(default: the bench config's, else python-can's configuration). "
                        + multicast.BUS_HELP)
    clock = parser.add_mutually_exclusive_group()
    clock.add_argument("--realtime", dest="realtime", action="store_true", default=True,
                       help="keep the recorded spacing (default)")
    clock.add_argument("--fast", dest="realtime", action="store_false",
                       help="send the frames back to back")
    parser.add_argument("--frames", metavar="NAMES",
                        help="only these messages: DBC names or IDs, comma-separated "
                        "(e.g. LoadCell,Setpoint)")
    parser.add_argument("--error-frames", action="store_true",
                        help="also send the log's error frames")
    parser.add_argument("--skip", type=seconds, default=60.0, metavar="S",
                        help="real time: shorten recorded silences longer than S (default 60)")
    parser.add_argument("--gap", type=seconds, default=0.0, metavar="S",
                        help="fast: at least S between frames (default 0)")
    parser.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    console = cli_console()
    # The whole log is read once before the bus opens: a corrupt, truncated or empty log is a
    # setup error (exit 3), not "0 frames replayed".
    count_frames(args.log)
    # The bench's bus with its keywords, or --bus (hil config shows which).
    bench = bench_from_args(args)
    codec = None
    if args.frames and (bench.value("dbc") or bench.value("mapping")):
        from hil.protocol import load_codec

        codec = load_codec(bench.value("dbc"), bench.value("mapping"))  # the names of its DBC
    ids = frame_ids(args.frames.split(","), codec) if args.frames else None
    if ids is not None and not ids:
        raise ConfigError(f"got {args.frames!r}; expected DBC message names or IDs, e.g. "
                          "LoadCell,Setpoint", field="--frames")
    bus = open_bus(bench.value("bus"), **bench.bus_kwargs())
    stop = threading.Event()
    console.print(f"hil replay: [cyan]{args.log}[/] onto [cyan]{opened_label(bus)}"
                  f"[/], {'real time' if args.realtime else 'fast'}"
                  + (f", only {args.frames}" if args.frames else ""), highlight=False)
    try:
        stats = replay(args.log, bus, realtime=args.realtime, ids=ids,
                       error_frames=args.error_frames, skip_s=args.skip, gap_s=args.gap,
                       stop=stop)
    finally:
        # A bus whose other end has gone (a closed pty) fails to say goodbye: nothing to do.
        with contextlib.suppress(can.CanError, OSError):
            bus.shutdown()
    console.print(
        f"{'stopped after' if stats.stopped else 'replayed'} {stats.sent} frames "
        f"({stats.recorded_s:.1f} s recorded) in {stats.wall_s:.1f} s wall"
        + (f"; {stats.skipped} left out" if stats.skipped else "")
        + (f"; [red]{stats.failed} could not be sent[/]" if stats.failed else ""),
        highlight=False)
    if stats.lateness_p99_us is not None:
        from hil.runner.realtime import GRANT_HINT, refused

        console.print(f"hil replay: frames went out within {fmt_value(stats.lateness_p99_us)} us "
                      "of their recorded spacing (p99; a watcher judges the LoadCell sender's "
                      "schedule by 1000 us)", highlight=False)
        for note in refused(stats.scheduling):
            console.print(f"[yellow]hil replay: {note}[/]; {GRANT_HINT}", highlight=False)
    if stats.bus_broken:
        console.print(f"[red]hil replay: stopped early[/]: {stats.bus_broken}", highlight=False)
    if stats.stopped:
        return 130
    if stats.sent == 0 and stats.skipped:
        # Nothing of the log went out: a watcher would judge an empty bus, not this log.
        print(f"hil replay: error: --frames {args.frames}: no frame of {args.log} matched "
              f"({stats.skipped} left out); expected DBC message names or IDs the log holds",
              file=sys.stderr)
        return 3
    return 1 if stats.failed else 0
