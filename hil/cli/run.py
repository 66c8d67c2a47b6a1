"""``hil run``: one scenario against one controller, judged, with report, trace and bus log.

Exit codes: 0 pass, 1 fail, 2 inconclusive (the bench missed its own schedule), 3 usage or setup
error, 4 incomplete (``hil check`` and ``hil report`` of a run that did not finish), 130 aborted
with Ctrl-C, 143 stopped by SIGTERM, 129 by SIGHUP (the shell's 128 + signal). A stopped run's
files hold everything recorded until then and its report says ``aborted``; a run that was killed
(SIGKILL, a power cut) leaves ``report.json`` saying ``incomplete``.

Without ``--out`` every run gets a folder of its own, ``runs/<scenario>-<controller>-<time>``
(``-2``, ``-3``, ... when two runs start in the same second).
"""

from __future__ import annotations

import argparse
import contextlib
import math
import signal
import sys
import threading
import time
from pathlib import Path

from rich.console import Console

from hil.benchconfig import BenchConfig
from hil.bus import multicast
from hil.checks import Outcome
from hil.checks.measurement import format_figure
from hil.cli import console as cli_console
from hil.cli import exit_code
from hil.cli.argtypes import (
    add_limit_argument,
    bus_log_name,
    deadband_lbf,
    duration_s,
    latency_ms,
    limits_from,
    seed,
)
from hil.cli.config import add_bench_arguments, apply_args, bench_from_args
from hil.cli.signals import stop_on_signals
from hil.errors import ConfigError
from hil.faults import FaultSchedule, FaultWindow, parse_fault
from hil.runner.controller import LINKS
from hil.runner.loop import CONTROLLER_LATENCY_S, ClosedLoop
from hil.runner.run import RunOptions, RunResult, run_unstalled
from hil.scenarios import known_scenarios


def fault_spec(text: str) -> FaultWindow:
    """argparse type: one ``--fault``, validated against the catalogue (a usage error
    otherwise, exit 3)."""
    try:
        return parse_fault(text)
    except ConfigError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def add_run_arguments(parser: argparse.ArgumentParser) -> None:
    """The options ``hil run`` shares with other subcommands."""
    parser.add_argument(
        "--scenario", default="paper-step",
        help=f"scenario name ({', '.join(known_scenarios())}) or path to a .toml file",
    )
    add_bench_arguments(parser)
    parser.add_argument("--deadband", type=deadband_lbf, metavar="LBF",
                        help="controller deadband in lbf, > 0 and <= 100 (default: the "
                        "scenario's)")
    parser.add_argument("--bus", metavar="SPEC",
                        help="interface:channel[@bitrate], e.g. virtual:hil, slcan-pty, "
                        "slcan:/dev/ttyACM0@500000, socketcan:vcan0, udp_multicast:239.74.163.2; "
                        "default: the bench config's (hil config), else the in-process virtual "
                        "bus (stub) or python-can's configuration. "
                        + multicast.BUS_HELP)
    parser.add_argument("--link", choices=LINKS, default=None,
                        help="where a stub controller runs: lockstep (stepped in the bench's "
                        "thread; the default with --fast and no --bus), thread (on python-can's "
                        "virtual bus; the default with --realtime or a virtual --bus), process "
                        "(on --bus; the default with any other bus)")
    parser.add_argument("--seed", type=seed, default=0, help="load-cell noise seed")
    parser.add_argument("--dbc", metavar="FILE",
                        help="the controller's DBC (default: fixtures/vbs.dbc)")
    parser.add_argument("--mapping", metavar="FILE",
                        help="TOML mapping of the bench's roles onto the DBC's messages and "
                        "signals (default: fixtures/vbs.toml; docs/protocol.md)")
    parser.add_argument("--duration", type=duration_s, metavar="S",
                        help="cut the scenario short after S seconds (at most a week)")
    parser.add_argument("--plant", metavar="PROFILE", help="plant profile over the scenario's")
    parser.add_argument("--fault", type=fault_spec, action="append", default=[],
                        metavar="KIND@START[+DUR][:k=v,...]",
                        help="a timed fault over the scenario's, repeatable, e.g. "
                        "bus.silence@100+3 or sensor.offset@60+30:offset_lbf=8 (hil faults "
                        "lists the kinds)")
    parser.add_argument("--latency-ms", type=latency_ms, default=CONTROLLER_LATENCY_S * 1000.0,
                        help="fast mode: modelled controller latency, 0 to 1000 ms "
                        f"(default {CONTROLLER_LATENCY_S * 1000.0:g} ms)")
    parser.add_argument("--param", type=_study_param, action="append", default=[],
                        metavar="NAME=VALUE",
                        help="a study parameter over the profile, e.g. fill_rate_factor=0.8 "
                        "(repeatable; the names in docs/studies.md): how a study's case is "
                        "run again on its own")


def _study_param(text: str) -> tuple[str, float]:
    from hil.errors import ConfigError
    from hil.study.parameters import check_value

    name, sep, value = text.partition("=")
    try:
        number = float(value)
    except ValueError:
        number = None
    if not sep or number is None:
        raise argparse.ArgumentTypeError(f"expected NAME=NUMBER, got {text!r}")
    try:
        return name.strip(), check_value(name.strip(), number)
    except ConfigError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "run", help="run a scenario against a controller and judge it",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_run_arguments(parser)
    parser.add_argument("--out", type=Path, metavar="DIR",
                        help="folder for report.json, trace.csv and bus.blf (default: a new "
                        "<out>/<scenario>-<controller>-<time>[-N], <out> the bench config's, "
                        "else runs)")
    add_limit_argument(parser)
    parser.add_argument("--bus-log", type=bus_log_name, default="bus.blf", metavar="NAME",
                        help="bus log file name; the suffix picks python-can's writer "
                        "and reader (.blf, .asc, .log, .csv, .trc, .db)")
    parser.add_argument("--no-dashboard", dest="dashboard", action="store_false", default=True,
                        help="plain progress lines instead of the live dashboard")
    parser.add_argument("--html", choices=HTML_WHEN, default="auto",
                        help="report.html: auto (drawn in the background after a fast run, "
                        "before exiting after a real-time one), wait, background, or off "
                        "(later: hil report DIR)")
    parser.set_defaults(func=_run)


def options_from_args(args: argparse.Namespace, out_dir: Path | None,
                      bench: BenchConfig | None = None) -> RunOptions:
    """The run's options: the command line over the bench config over the defaults."""
    if bench is None:
        bench = BenchConfig()
        apply_args(bench, args)
    return RunOptions(
        scenario=args.scenario,
        controller=bench.value("controller"),
        deadband_lbf=args.deadband,
        fast=bench.fast,
        bus=bench.value("bus"),
        link=getattr(args, "link", None),
        seed=args.seed,
        duration_s=args.duration,
        out_dir=out_dir,
        bus_log=getattr(args, "bus_log", "bus.blf"),
        controller_latency_s=args.latency_ms / 1000.0,
        bench_limits=bench.file_limits,
        limits=limits_from(args.limit),
        plant=args.plant,
        faults=FaultSchedule(tuple(getattr(args, "fault", None) or ())),
        dbc=bench.value("dbc"),
        mapping=bench.value("mapping"),
        overrides=dict(getattr(args, "param", None) or []),
        bus_kwargs=bench.bus_kwargs(),
        stub_start_timeout_s=bench.value("stub_start_timeout_s"),
    )


def _default_out(args: argparse.Namespace, base_folder: Path = Path("runs"),
                 controller: str = "kf") -> tuple[Path, list[Path]]:
    """A new folder under ``base_folder`` (``runs/``), made here so that no other run can take
    it: two runs started in the same second get ``...-HHMMSS`` and ``...-HHMMSS-2``. Returns
    it and the folders this call created, deepest first (a setup error removes them again)."""
    stem = Path(args.scenario).stem
    base = Path(base_folder) / f"{stem}-{controller}-{time.strftime('%Y%m%d-%H%M%S')}"
    # Every folder made here, deepest first (the bench config's out may be several deep).
    created = [p for p in (base.parent, *base.parent.parents) if not p.exists()]
    base.parent.mkdir(parents=True, exist_ok=True)
    for n in range(1, 1000):
        candidate = base if n == 1 else base.with_name(f"{base.name}-{n}")
        try:
            candidate.mkdir()  # atomic: exactly one process creates a given folder
        except FileExistsError:
            continue
        return candidate, [candidate, *created]
    raise FileExistsError(f"{base}: 999 folders of that name already")


#: When ``hil run`` draws report.html (``--html``).
HTML_WHEN = ("auto", "wait", "background", "off")


def print_result(console: Console, result: RunResult) -> None:
    """The checks table and the verdict."""
    from rich.table import Table

    table = Table("check", "value", "limit", "outcome", title="checks")
    for m in result.measurements:
        if m.name.startswith("estimate."):
            continue
        value = "n/a" if not math.isfinite(m.value) else f"{format_figure(m.value)} {m.unit}"
        if m.name in result.loop.record.not_judged:
            outcome = "[dim]not judged[/]"
        else:
            style = {Outcome.PASS: "green", Outcome.FAIL: "bold red",
                     Outcome.INFO: "dim"}[m.outcome]
            shown = "n/a" if m.detail.startswith("not applicable") else m.outcome.value
            outcome = f"[{style}]{shown}[/]"
        table.add_row(m.name, value, str(m.limit or ""), outcome)
    console.print(table)
    for m in result.failures():
        console.print(f"[red]FAIL[/] {m.summary()}")
    for m in result.measurements:
        if m.unknown:  # not judged for want of evidence: it stops the pass, so say why
            console.print(f"[yellow]unknown[/] {m.name}: {m.detail}", highlight=False)
    for why in sorted(set(result.loop.record.not_judged.values())):
        names = sorted(n for n, w in result.loop.record.not_judged.items() if w == why)
        console.print(f"[dim]not judged[/] {', '.join(names)}: {why}", highlight=False)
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


def warn_scheduling(console: Console, notes: list[str]) -> None:
    """Say at the start of a real-time run what the OS refused (and how to grant it)."""
    from hil.runner.realtime import GRANT_HINT, refused

    for note in refused(notes):
        console.print(f"[yellow]hil run: {note}[/]; the bench's timing will be less steady; "
                      f"{GRANT_HINT}", highlight=False, markup=True)


def _run(args: argparse.Namespace) -> int:
    console = cli_console()
    limits_from(args.limit)  # a --limit naming no check: exit 3 before anything is made
    bench = bench_from_args(args)
    out_dir, made = (args.out, []) if args.out is not None else _default_out(
        args, bench.value("out"), bench.value("controller"))
    options = options_from_args(args, out_dir, bench)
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
        f"hil run: scenario [cyan]{args.scenario}[/], controller [cyan]{options.controller}[/], "
        f"{'fast (simulated time)' if options.fast else 'real time'}, output {out_dir}"
        + (f", bench config {bench.path}" if bench.path else ""),
        highlight=False)
    with stop_on_signals(stop) as received:
        try:
            result = run_unstalled(options, stop=stop, on_loop=view.attach,
                                   on_scheduling=lambda notes: warn_scheduling(console, notes))
        except BaseException:
            for folder in made:  # a setup error leaves no empty folder of ours behind
                with contextlib.suppress(OSError):
                    folder.rmdir()
            raise
        finally:
            view.close()
        if result.report.get("stalled_runs"):
            console.print(f"hil run: the host stalled {result.report['stalled_runs']} run(s) "
                          "before this one past timing.loadcell_gap_max_s (the stub's watchdog "
                          "may have closed for it); the files are this run's", highlight=False)
        print_result(console, result)
        if result.write_error is not None:
            print(f"hil run: error: {result.write_error}; verdict {result.verdict.value}",
                  file=sys.stderr)
            return exit_code(result.verdict)
        console.print(f"files: {out_dir}/report.json, trace.csv, {options.bus_log}",
                      highlight=False)
        html = getattr(args, "html", "auto")
        if html != "off":
            # With plots, if matplotlib is there. After a fast run, drawing them would take
            # longer than the run: the page is drawn by a process of its own, from the files.
            from hil.report import report_after_run

            report_after_run(out_dir, console,
                             background=html == "background" or (html == "auto" and options.fast))
    if received:
        name = signal.Signals(received[0]).name
        console.print(f"hil run: stopped by {name}", highlight=False)
        return 128 + received[0]
    return exit_code(result.verdict)

