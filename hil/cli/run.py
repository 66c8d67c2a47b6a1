"""``hil run``: one scenario against one controller, judged, with report, trace and bus log.

Exit codes: 0 pass, 1 fail, 2 inconclusive (the bench missed its own schedule), 3 usage or setup
error, 130 aborted with Ctrl-C (the files then hold everything recorded until then).
"""

from __future__ import annotations

import argparse
import math
import threading
import time
from pathlib import Path

from rich.console import Console

from hil.checks import Outcome
from hil.cli import exit_code
from hil.cli.argtypes import non_negative_float, non_negative_int, positive_float
from hil.runner.controller import CONTROLLERS
from hil.runner.loop import CONTROLLER_LATENCY_S, ClosedLoop
from hil.runner.run import RunOptions, RunResult, run_bench
from hil.scenarios import known_scenarios


def add_run_arguments(parser: argparse.ArgumentParser) -> None:
    """The options ``hil run`` shares with other subcommands."""
    parser.add_argument(
        "--scenario", default="paper-step",
        help=f"scenario name ({', '.join(known_scenarios())}) or path to a .toml file",
    )
    parser.add_argument("--controller", choices=CONTROLLERS, default="kf",
                        help="ma/kf: start the firmware stub; external: one already on the bus")
    parser.add_argument("--deadband", type=positive_float, metavar="LBF",
                        help="controller deadband in lbf (default: the scenario's)")
    clock = parser.add_mutually_exclusive_group()
    clock.add_argument("--fast", dest="fast", action="store_true", default=True,
                       help="simulated time in lock-step with the controller (default)")
    clock.add_argument("--realtime", dest="fast", action="store_false",
                       help="wall-clock real time")
    parser.add_argument("--bus", metavar="SPEC",
                        help="interface:channel[@bitrate], e.g. virtual:hil, slcan-pty, "
                        "slcan:/dev/ttyACM0@500000, socketcan:vcan0, udp_multicast:239.74.163.2; "
                        "default: in-process virtual bus (stub) or python-can's configuration")
    parser.add_argument("--seed", type=non_negative_int, default=0, help="load-cell noise seed")
    parser.add_argument("--duration", type=positive_float, metavar="S",
                        help="cut the scenario short after S seconds")
    parser.add_argument("--plant", metavar="PROFILE", help="plant profile over the scenario's")
    parser.add_argument("--latency-ms", type=non_negative_float,
                        default=CONTROLLER_LATENCY_S * 1000.0,
                        help="fast mode: modelled controller latency "
                        f"(default {CONTROLLER_LATENCY_S * 1000.0:g} ms)")


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "run", help="run a scenario against a controller and judge it",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_run_arguments(parser)
    parser.add_argument("--out", type=Path, metavar="DIR",
                        help="folder for report.json, trace.csv and bus.blf "
                        "(default: runs/<scenario>-<controller>-<time>)")
    parser.add_argument("--bus-log", default="bus.blf", metavar="NAME",
                        help="bus log file name; the suffix picks python-can's writer "
                        "(.blf, .asc, .log, .csv, .trc, .mf4)")
    parser.add_argument("--no-dashboard", dest="dashboard", action="store_false", default=True,
                        help="plain progress lines instead of the live dashboard")
    parser.set_defaults(func=_run)


def options_from_args(args: argparse.Namespace, out_dir: Path | None) -> RunOptions:
    return RunOptions(
        scenario=args.scenario,
        controller=args.controller,
        deadband_lbf=args.deadband,
        fast=args.fast,
        bus=args.bus,
        seed=args.seed,
        duration_s=args.duration,
        out_dir=out_dir,
        bus_log=getattr(args, "bus_log", "bus.blf"),
        controller_latency_s=args.latency_ms / 1000.0,
        plant=args.plant,
    )


def _default_out(args: argparse.Namespace) -> Path:
    stem = Path(args.scenario).stem
    return Path("runs") / f"{stem}-{args.controller}-{time.strftime('%Y%m%d-%H%M%S')}"


def print_result(console: Console, result: RunResult) -> None:
    """The checks table and the verdict."""
    from rich.table import Table

    table = Table("check", "value", "limit", "outcome", title="checks")
    for m in result.measurements:
        if m.name.startswith("estimate."):
            continue
        value = "n/a" if not math.isfinite(m.value) else f"{m.value:.4g} {m.unit}"
        style = {Outcome.PASS: "green", Outcome.FAIL: "bold red", Outcome.INFO: "dim"}[m.outcome]
        table.add_row(m.name, value, str(m.limit or ""), f"[{style}]{m.outcome.value}[/]")
    console.print(table)
    for m in result.failures():
        console.print(f"[red]FAIL[/] {m.summary()}")
    colour = {"pass": "green", "fail": "red"}.get(result.verdict.value, "yellow")
    d = result.report["durations"]
    speed = d["speed_vs_real_time"]
    console.print(
        f"verdict: [bold {colour}]{result.verdict.value}[/] "
        f"({d['simulated_s']:.1f} s simulated in {d['wall_s']:.2f} s wall"
        + (f", {speed:,.0f}x real time" if speed else "") + ")"
    )


class ProgressLines:
    """Plain progress lines every 10 % of the run (for CI and pipes)."""

    def __init__(self, console: Console):
        self.console = console
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def attach(self, loop: ClosedLoop) -> None:
        self._thread = threading.Thread(target=self._main, args=(loop,), daemon=True)
        self._thread.start()

    def _main(self, loop: ClosedLoop) -> None:
        next_fraction = 0.1
        while not self._stop.wait(0.2):
            snap = loop.snapshot()
            if snap.duration_s and snap.t_s / snap.duration_s >= next_fraction:
                self.console.print(
                    f"t={snap.t_s:7.1f}s  setpoint {snap.setpoint_lbf:6.2f}±{snap.deadband_lbf:g}"
                    f"  true {snap.force_true_lbf:6.2f}  estimate {snap.estimate_lbf:6.2f} lbf"
                    f"  fill {snap.fill_opens} vent {snap.vent_opens} opens"
                    f"  missed {snap.missed_replies}", highlight=False)
                next_fraction += 0.1

    def close(self) -> None:
        self._stop.set()
        if self._thread:
            self._thread.join(timeout=1)


def _run(args: argparse.Namespace) -> int:
    console = Console(stderr=False)
    out_dir = args.out or _default_out(args)
    options = options_from_args(args, out_dir)
    stop = threading.Event()
    view = None
    if args.dashboard and console.is_terminal:
        try:
            from hil.dashboard import Dashboard

            view = Dashboard(console)
        except ImportError:
            view = None
    if view is None:
        view = ProgressLines(console)
    console.print(
        f"hil run: scenario [cyan]{args.scenario}[/], controller [cyan]{args.controller}[/], "
        f"{'fast (simulated time)' if args.fast else 'real time'}, output {out_dir}",
        highlight=False)
    try:
        result = run_bench(options, stop=stop, on_loop=view.attach)
    finally:
        view.close()
    print_result(console, result)
    console.print(f"files: {out_dir}/report.json, trace.csv, {options.bus_log}", highlight=False)
    from hil.report import report_after_run  # report.html with plots, if matplotlib is there

    report_after_run(out_dir, console)
    return exit_code(result.verdict)

