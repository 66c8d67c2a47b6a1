"""``hil tune``: the smallest deadband whose pass rate holds a target with a given confidence.

Exit codes: 0 an answer was found, 1 no band in the range qualifies, 2 the search could not
tell (budget spent, or the widest band undecided), 3 bad options, 130 Ctrl-C, 143 SIGTERM, 129
SIGHUP (after stopping the workers, printing and writing ``--json`` for what finished).
"""

from __future__ import annotations

import argparse
import signal
import threading
import time
from pathlib import Path
from typing import Any

from rich.table import Table

from hil.benchconfig import load_bench_config
from hil.cli import EXIT_ABORTED
from hil.cli import console as cli_console
from hil.cli.argtypes import (
    MAX_DEADBAND_LBF,
    MIN_DEADBAND_LBF,
    bounded_int,
    deadband_lbf,
    duration_s,
    seed,
)
from hil.cli.signals import stop_on_signals
from hil.errors import ConfigError

#: Defaults: the paper's plant and scenario over the paper's range of bands. The budget at the
#: slowest rate measured on two shared cores (2.5 cases a second, ``docs/tune.md``) is under
#: seven minutes; the paper's searches stop well before it.
DEFAULT_DEADBANDS = "0.5..8"
DEFAULT_CASES = 200
DEFAULT_BUDGET = 1000


def deadband_range(text: str) -> tuple[str, Any]:
    """argparse type: ``LO..HI`` (a log-spaced grid) or ``A,B,C`` (those bands), in lbf."""
    text = text.strip()
    if ".." in text:
        low_text, _, high_text = text.partition("..")
        try:
            low, high = deadband_lbf(low_text), deadband_lbf(high_text)
        except argparse.ArgumentTypeError as error:
            raise argparse.ArgumentTypeError(f"in {text!r}: {error}") from None
        if low > high:
            raise argparse.ArgumentTypeError(f"expected LO..HI with LO <= HI, got {text!r}")
        return ("range", (low, high))
    try:
        bands = [deadband_lbf(part) for part in text.split(",") if part.strip()]
    except argparse.ArgumentTypeError as error:
        raise argparse.ArgumentTypeError(f"in {text!r}: {error}") from None
    if not bands:
        raise argparse.ArgumentTypeError(
            f"expected LO..HI or a comma-separated list of deadbands in lbf, got {text!r}")
    return ("list", sorted(set(bands)))


def fraction(text: str) -> float:
    """argparse type: a number strictly between 0 and 1."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not 0.0 < value < 1.0:
        raise argparse.ArgumentTypeError(
            f"expected a number strictly between 0 and 1, got {text}")
    return value


fraction.__name__ = "fraction"


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    from hil.study.confidence import METHODS

    parser = subparsers.add_parser(
        "tune", help="the smallest deadband that holds a pass rate, with confidence")
    parser.add_argument("--controller", choices=("ma", "kf"), default=None,
                        help="the stub controller to tune (required, unless a --study file "
                        "lists one)")
    parser.add_argument("--deadbands", type=deadband_range, default=None,
                        metavar="LO..HI|A,B,..",
                        help=f"bands to search, lbf: a range (log-spaced, see --per-octave) or "
                        f"a list, each {MIN_DEADBAND_LBF:g} to {MAX_DEADBAND_LBF:g} "
                        f"(default {DEFAULT_DEADBANDS}, or a --study file's deadbands_lbf)")
    parser.add_argument("--per-octave", type=bounded_int(1, 64), default=4, metavar="N",
                        help="grid points per doubling of the band in a range (default 4)")
    parser.add_argument("--cases", type=bounded_int(1, 100_000), default=None,
                        metavar="N",
                        help=f"most cases at one deadband (default {DEFAULT_CASES}, or a "
                        "--study file's cases)")
    parser.add_argument("--budget", type=bounded_int(1, 10_000_000), default=DEFAULT_BUDGET,
                        metavar="N",
                        help=f"most cases in all (default {DEFAULT_BUDGET})")
    parser.add_argument("--batch", type=bounded_int(1, 100_000), default=10, metavar="N",
                        help="first batch of cases at a band; later ones grow (default 10)")
    parser.add_argument("--pass-rate", type=fraction, default=0.95, metavar="P",
                        help="the pass rate a band must hold (default 0.95)")
    parser.add_argument("--confidence", type=fraction, default=0.95, metavar="C",
                        help="one-sided confidence that it holds it (default 0.95)")
    parser.add_argument("--method", choices=METHODS, default=METHODS[0],
                        help="binomial bound (default clopper-pearson, exact)")
    parser.add_argument("--seed", type=seed, default=None, metavar="N",
                        help="root seed; case i is draw i of SeedSequence(N): its noise seed "
                        "and its parameters, the same as hil sweep's (default 0, or a "
                        "--study file's root_seed)")
    parser.add_argument("--scenario", default=None,
                        help="a scenario name or TOML file (default paper-step, or a --study "
                        "file's)")
    parser.add_argument("--duration", type=duration_s, metavar="S",
                        help="cut every run to S seconds of the scenario (default: whole, or "
                        "a --study file's duration_s)")
    parser.add_argument("--workers", type=bounded_int(1, 256), metavar="N",
                        help="worker processes, 1 to 256 (default: one per core)")
    parser.add_argument("--study", type=Path, metavar="FILE",
                        help="a study file (docs/studies.md): its scenario, controller, "
                        "deadbands, cases, root seed, duration and [uncertainty] "
                        "distributions (over the scenario's own); options given here win "
                        "over it")
    parser.add_argument("--dask", metavar="ADDRESS",
                        help="run on Dask: a scheduler tcp://HOST:PORT, or local[:N] for a "
                        "LocalCluster of N workers (needs the 'cluster' extra)")
    parser.add_argument("--json", type=Path, metavar="FILE", help="also write the result as JSON")
    parser.add_argument("--html", type=Path, metavar="FILE",
                        help="also write an HTML report: the curve, typical and worst runs, "
                        "failed cases (needs matplotlib)")
    parser.set_defaults(func=_run)


def grid_of(spec: tuple[str, Any], per_octave: int) -> list[float]:
    """The deadbands a ``--deadbands`` value names."""
    from hil.study.tune import log_grid

    kind, value = spec
    return log_grid(*value, per_octave=per_octave) if kind == "range" else list(value)


def _pct(value: float) -> str:
    return f"{100 * value:.1f} %"


def render_curve(summary: dict[str, Any]) -> Table:
    """The pass-rate curve: one row per band measured, narrowest first."""
    conf = summary["confidence"]
    table = Table("band lbf", "cases", "passed", "pass rate", f"{conf:.0%} interval",
                  "lower bound", "status", "fails most",
                  title=f"pass rate per deadband, {summary['controller'].upper()} on "
                  f"{summary['scenario']}", pad_edge=False)
    colour = {"qualifies": "green", "fails": "red", "undecided": "yellow"}
    answer = summary["smallest_stable_deadband_lbf"]
    for row in summary["curve"]:
        low, high = row["interval"]
        worst = ", ".join(f"{c['check']} {c['cases']}" for c in row["failing_checks"][:2])
        mark = " ◀" if row["deadband_lbf"] == answer else ""
        table.add_row(
            f"±{row['deadband_lbf']:g}{mark}", str(row["cases"]), str(row["passed"]),
            _pct(row["pass_rate"]), f"{_pct(low)} – {_pct(high)}", _pct(row["lower_bound"]),
            f"[{colour.get(row['status'], 'white')}]{row['status']}[/]", worst or "-")
    return table


def failing_below(summary: dict[str, Any], top: int = 4) -> list[str]:
    """Per band below the answer (every band when there is none): the checks failing most."""
    answer = summary["smallest_stable_deadband_lbf"]
    lines = []
    for row in summary["curve"]:
        if answer is not None and row["deadband_lbf"] >= answer:
            continue
        failed = row["cases"] - row["passed"]
        checks = ", ".join(f"{c['check']} in {c['cases']}" for c in row["failing_checks"][:top])
        lines.append(f"  ±{row['deadband_lbf']:g} lbf: {failed}/{row['cases']} cases failed"
                     + (f": {checks}" if checks else ""))
    return lines


def paper_smallest(controller: str) -> float | None:
    """The narrowest band the paper saw the controller hold (``hil.runner.sweep.PAPER_HOLDS``)."""
    from hil.runner.sweep import PAPER_HOLDS

    held = [band for (c, band), holds in PAPER_HOLDS.items() if c == controller and holds]
    return min(held, default=None)


def _is_paper_run(args: argparse.Namespace, uncertainty: Any = None) -> bool:
    # The paper's bands are its nominal plant's: under uncertainty they are no comparison.
    return args.scenario == "paper-step" and args.duration is None and not uncertainty


def resolve_study(args: argparse.Namespace) -> Any:
    """Fill what the command line left out from ``--study`` (then the defaults), as
    ``hil sweep`` does, and return the study's uncertainty (None without a file).

    Every key of a study file applies to a tune: ``controllers`` must then name the one
    controller to tune (unless ``--controller`` does), ``deadbands_lbf`` are the bands
    searched, ``cases`` the most cases at one band (a sweep's draws per band: the same
    cases).

    Raises:
        ConfigError: naming the file and key a tune cannot take, or the missing option.
    """
    from hil.study.definition import StudyFile, load_study

    study = load_study(args.study) if args.study else StudyFile()
    source = str(args.study) if args.study else None
    if args.controller is None:
        if study.controllers is None:
            raise ConfigError("required: the stub controller to tune, ma or kf",
                              field="--controller")
        if len(study.controllers) != 1:
            raise ConfigError(f"got {study.controllers}; hil tune tunes one controller: name "
                              "it with --controller or list only it", source=source,
                              field="controllers")
        args.controller = study.controllers[0]
    if args.deadbands is None and study.deadbands_lbf is not None:
        for i, band in enumerate(study.deadbands_lbf):
            if not MIN_DEADBAND_LBF <= band <= MAX_DEADBAND_LBF:
                raise ConfigError(
                    f"got {band!r}; expected {MIN_DEADBAND_LBF:g} to {MAX_DEADBAND_LBF:g} lbf "
                    "(the DBC's Deadband_lbf range and resolution)", source=source,
                    field=f"deadbands_lbf[{i}]")
        args.deadbands = ("list", sorted(set(study.deadbands_lbf)))
    for name, key, default in (("deadbands", None, deadband_range(DEFAULT_DEADBANDS)),
                               ("cases", "cases", DEFAULT_CASES),
                               ("seed", "root_seed", 0),
                               ("scenario", "scenario", "paper-step"),
                               ("duration", "duration_s", None)):
        if getattr(args, name) is None:
            value = getattr(study, key) if key else None
            setattr(args, name, value if value is not None else default)
    return study.uncertainty if args.study else None


def _run(args: argparse.Namespace) -> int:
    from hil.files import writable_file
    from hil.study.tune import Settings, search
    from hil.study.tune_cases import StudyCases

    if args.json:
        writable_file(args.json, "--json")
    if args.html:
        from hil.report.plots import have_matplotlib

        writable_file(args.html, "--html")
        if not have_matplotlib():
            raise ConfigError("the HTML report needs matplotlib: pip install 'vbs-hil[plot]'",
                              field="--html")
    uncertainty = resolve_study(args)
    grid = grid_of(args.deadbands, args.per_octave)
    settings = Settings(pass_rate=args.pass_rate, confidence=args.confidence,
                        max_cases_per_deadband=args.cases, budget=args.budget,
                        batch=args.batch, method=args.method)
    console = cli_console(highlight=False)
    runner = StudyCases(args.controller, scenario=args.scenario, root_seed=args.seed,
                        workers=args.workers, duration_s=args.duration,
                        uncertainty=uncertainty, dask=args.dask,
                        limits=load_bench_config().file_limits)
    runner.check(grid)
    console.print(
        f"hil tune: {args.controller.upper()} on {args.scenario}, {len(grid)} band"
        f"{'s' if len(grid) > 1 else ''} "
        f"±{grid[0]:g}..±{grid[-1]:g} lbf, root seed {args.seed}")
    console.print(
        f"  target: pass rate >= {args.pass_rate:g} with {args.confidence:.0%} confidence "
        f"({args.method}); at most {args.cases} cases a band, {args.budget} in all")
    start = time.perf_counter()

    def progress(point, state: str, used: int) -> None:
        console.print(f"  ±{point.deadband_lbf:g} lbf: {point.passed}/{point.cases} passed, "
                      f"{state} ({used} cases, {time.perf_counter() - start:.0f} s)")

    # SIGTERM (a CI runner's stop) and SIGHUP stop the search as Ctrl-C does, as in hil sweep:
    # the running batch is dropped, the workers stop, what finished is printed and written.
    # Around the search, and so from its end with no gap, a signal is only recorded: raised
    # while the summary is printed or written, it would lose it; the command exits with the
    # signal's code once the files are written.
    with stop_on_signals(threading.Event()) as late, runner:
        with stop_on_signals() as received:
            result = search(runner, grid, settings, on_batch=progress)
        wall = time.perf_counter() - start
        paper = paper_smallest(args.controller) \
            if _is_paper_run(args, runner.uncertainty) else None
        summary = {"controller": args.controller, "scenario": args.scenario,
                   "root_seed": args.seed, "duration_s": args.duration,
                   "study": str(args.study) if args.study else None,
                   "uncertainty": runner.uncertainty.to_dict(),
                   **result.to_dict(), "paper_smallest_stable_deadband_lbf": paper,
                   "wall_s": wall}
        answer = result.answer_lbf
        console.print()
        if answer is None:
            console.print(f"smallest stable deadband: [red]none in ±{grid[0]:g}..±{grid[-1]:g} "
                          "lbf[/]")
        else:
            console.print(f"smallest stable deadband: [green]±{answer:g} lbf[/]"
                          + ("" if result.decided else " [yellow](not settled)[/]"))
        console.print(f"  {result.reason}")
        if paper is not None:
            console.print(f"  the paper's (one field run per band, section IV.B): ±{paper:g} lbf")
        console.print(f"  {result.cases_used} cases in {wall:.0f} s; {result.assumption}")
        console.print(render_curve(summary))
        below = failing_below(summary)
        if below:
            console.print("failing checks below the answer:" if answer is not None
                          else "failing checks:")
            for line in below:
                console.print(line)
        if args.json:
            from hil.runner.recorder import write_json_atomically

            args.json.parent.mkdir(parents=True, exist_ok=True)
            # Whole or not at all: a signal while it is written leaves no half file.
            write_json_atomically(args.json, summary)
            console.print(f"written: {args.json}")
        if args.html and (result.interrupted or late):
            console.print(f"{args.html} not written: interrupted (the report runs cases again)")
        elif args.html:
            from hil.report.tune import write_tune_report

            # The report runs cases again: a signal stops it as it stops the search.
            try:
                with stop_on_signals() as reporting:
                    console.print(
                        f"report: {write_tune_report(summary, args.html, runner=runner)}")
            except KeyboardInterrupt:
                console.print(f"{args.html} not written: interrupted")
                result.interrupted = True
            received += reporting
    received += late
    if result.interrupted or received:
        by = signal.Signals(received[0]).name if received else "Ctrl-C"
        kept = f"; kept in {args.json}" if args.json else ""
        what = (f"{result.cases_used} cases finished, workers stopped" if result.interrupted
                else f"after the search had finished ({result.cases_used} cases)")
        cli_console(stderr=True).print(f"hil tune: interrupted by {by}: {what}{kept}",
                                       highlight=False)
        return 128 + received[0] if received else EXIT_ABORTED
    if answer is not None:
        return 0
    return 1 if result.decided else 2
