"""``hil check DIR_OR_LOG``: judge a recorded run again, from its files alone.

A run folder (``trace.csv``, ``report.json``, the bus log) gives back every check with the values
the run reported, judged by the limits and protocol it was run with (its ``report.json``). A bus
log alone gives what can be judged from the bus (timing, valves, the controller's estimate); the
checks that need the true plant force or the cylinder's air are listed as not judged, with the
reason. A bus log is judged as ``hil run`` judges: the defaults, then the bench config's limits,
``dbc`` and ``mapping`` (``hil config``), then ``--limit``, ``--dbc`` and ``--mapping``; the
output names the bench config read.

Exit codes as ``hil run``'s: 0 pass, 1 fail, 2 inconclusive (the bench missed its schedule),
3 usage or file error, 4 incomplete (the run did not finish: its ``report.json`` is still the one
written when it started, or ``trace.csv`` is shorter than the scenario), 130 aborted (the run
was stopped with Ctrl-C, SIGTERM or SIGHUP).

``report.json`` holds the size and sha256 of every file the run wrote; a folder whose trace or
bus log is not the one its report was made with (a file from another run, or changed since) is
not judged: a one-line error naming the file, exit 3.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from rich.console import Console
from rich.table import Table

from hil.checks import Measurement, Outcome, Verdict
from hil.checks.measurement import format_figure
from hil.cli import console as cli_console
from hil.cli import exit_code
from hil.cli.argtypes import add_limit_argument, limits_from
from hil.errors import ConfigError
from hil.files import writable_file
from hil.recorded import load, not_judged
from hil.runner.recorder import INCOMPLETE, TRACE_NAME


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "check", help="judge a recorded run again from its files (run folder or bus log)",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("path", type=Path, metavar="DIR_OR_LOG",
                        help="a run folder written by `hil run`, or a bus log python-can reads")
    add_limit_argument(parser)
    parser.add_argument("--json", type=Path, metavar="FILE",
                        help="also write the checks and the verdict as JSON")
    parser.add_argument("--dbc", metavar="FILE",
                        help="the DBC the log speaks (default: a run folder's own, from its "
                        "report.json; a bus log's: the bench config's, else fixtures/vbs.dbc)")
    parser.add_argument("--mapping", metavar="FILE",
                        help="the mapping of the bench's roles onto --dbc (docs/protocol.md)")
    parser.set_defaults(func=_run)


def checks_table(measurements: list[Measurement], *, show_estimate: bool = False) -> Table:
    """The checks as ``hil run`` prints them; unjudged checks say so."""
    table = Table("check", "value", "limit", "outcome", title="checks")
    for m in measurements:
        if m.name.startswith("estimate.") and not show_estimate:
            continue
        unjudged = m.outcome is Outcome.INFO and math.isnan(m.value) and m.limit is not None
        value = "n/a" if not math.isfinite(m.value) else f"{format_figure(m.value)} {m.unit}"
        if unjudged and m.detail.startswith("not applicable"):  # a fault check, no faults
            outcome = "[dim]n/a[/]"
        elif unjudged:
            outcome = "[dim]not judged[/]"
        else:
            style = {Outcome.PASS: "green", Outcome.FAIL: "bold red",
                     Outcome.INFO: "dim"}[m.outcome]
            outcome = f"[{style}]{m.outcome.value}[/]"
        table.add_row(m.name, value, str(m.limit or ""), outcome)
    return table


def print_checks(console: Console, measurements: list[Measurement], verdict: Verdict,
                 *, show_estimate: bool = False) -> None:
    """The table, every failure with when and why, what was not judged, and the verdict."""
    console.print(checks_table(measurements, show_estimate=show_estimate))
    for m in measurements:
        if m.outcome is Outcome.FAIL:
            console.print(f"[red]FAIL[/] {m.summary()}", highlight=False)
    missing = not_judged(measurements)
    if missing:
        reasons = sorted({m.detail for m in missing})
        console.print(f"[yellow]not judged[/] ({len(missing)}): "
                      + ", ".join(m.name for m in missing), highlight=False)
        for reason in reasons:
            console.print(f"  {reason}", highlight=False)
    colour = {"pass": "green", "fail": "red"}.get(verdict.value, "yellow")
    console.print(f"verdict: [bold {colour}]{verdict.value}[/]"
                  + (" (of the checks that could be judged)" if missing else ""))


def compare_with_report(measurements: list[Measurement], report: dict) -> list[str]:
    """Where the checks judged now differ from the ones the run reported."""
    mine = {m.name: m for m in measurements}
    differences = []
    for c in report.get("checks", []):
        m = mine.get(c["name"])
        if m is None:
            differences.append(f"{c['name']}: in report.json, not judged now")
            continue
        now = m.value if math.isfinite(m.value) else None
        then = c.get("value")
        same_value = (now is None and then is None) or (
            now is not None and then is not None
            and math.isclose(now, then, rel_tol=1e-6, abs_tol=1e-6))
        if not same_value or m.outcome.value != c.get("outcome"):
            differences.append(f"{c['name']}: {then} {c.get('outcome')} in report.json, "
                               f"{now} {m.outcome.value} now")
    return differences


def _run(args: argparse.Namespace) -> int:
    console = cli_console()
    if args.json:
        writable_file(args.json, "--json")
    cli_limits = limits_from(args.limit)
    run_folder = args.path.is_dir() and (args.path / TRACE_NAME).exists()
    bench = None
    codec = None
    if not run_folder:
        # A bench's bus log is judged as hil run judges: defaults < bench config < options.
        from hil.cli.config import bench_from_args

        bench = bench_from_args(args)
        dbc, mapping = bench.value("dbc"), bench.value("mapping")
    else:  # a run folder speaks the protocol its report.json names, unless told otherwise
        dbc, mapping = getattr(args, "dbc", None), getattr(args, "mapping", None)
    if dbc or mapping:
        from hil.protocol import load_codec

        codec = load_codec(dbc, mapping)
    run = load(args.path, codec)
    run.limits = bench.limits if bench is not None else {**run.limits, **cli_limits}
    measurements, outcome = run.judge()
    what = ("run folder" if args.path.is_dir() else "bus log") + (
        f", bus log {run.bus_log.name}" if run.bus_log and args.path.is_dir() else "")
    console.print(f"hil check: [cyan]{args.path}[/] ({what}; {run.record.samples} samples, "
                  f"{run.record.duration_s:.1f} s, {run.record.clock} clock)", highlight=False)
    if bench is not None:
        console.print(f"bench config {bench.path}: its limits, dbc and mapping (hil config)"
                      if bench.path else "no bench config: the default limits and protocol",
                      highlight=False)
    elif (run.report or {}).get("record"):
        console.print("judged by the run's own limits and protocol (report.json)"
                      + (", --limit over them" if cli_limits else "")
                      + (", --dbc/--mapping over its protocol" if dbc or mapping else ""),
                      highlight=False)
    for note in run.notes:
        console.print(f"[yellow]note[/]: {note}", highlight=False)
    print_checks(console, measurements, outcome, show_estimate=not run.has_true_force)
    # An unfinished run's report.json holds no judgement to compare with.
    if run.report and not args.limit and run.report.get("verdict") != INCOMPLETE:
        differences = compare_with_report(measurements, run.report)
        if run.report.get("verdict") != outcome.value:
            differences.append(f"verdict: {run.report.get('verdict')} in report.json, "
                               f"{outcome.value} now")
        if differences:
            console.print("[yellow]differs from the run's report.json[/]:", highlight=False)
            for line in differences:
                console.print(f"  {line}", highlight=False)
        else:
            console.print(f"same as the run's report.json: {len(run.report.get('checks', []))} "
                          f"checks, verdict {run.report.get('verdict')}", highlight=False)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({
            "source": str(args.path), "verdict": outcome.value,
            "checks": [m.to_dict() for m in measurements], "notes": run.notes,
        }, indent=2, allow_nan=False) + "\n")
    if not measurements and not run.record.samples and not run.incomplete:
        raise ConfigError("nothing to judge: no samples", source=str(args.path))
    return exit_code(outcome)
