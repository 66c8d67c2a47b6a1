"""``hil sweep``: the paper's table, every controller at every deadband over several draws, and
Monte-Carlo studies of it under uncertainty (``--study FILE``), on local processes or Dask.

Exit codes: 0 done (and, on the nominal plant, the paper's table agrees), 1 a row disagrees with
the paper (a row with a failed case fails, whatever its other cases), 2 no row disagrees but one
is undetermined (no case failed, one ended in error or inconclusive), 3 usage or setup error,
130 interrupted by Ctrl-C, 143 by SIGTERM, 129 by SIGHUP (what finished is kept: ``--table``,
``--json``).
"""

from __future__ import annotations

import argparse
import math
import signal
import threading
import time
from pathlib import Path
from typing import Any

from rich.table import Table

from hil.benchconfig import load_bench_config
from hil.cli import EXIT_ABORTED
from hil.cli import console as cli_console
from hil.cli.argtypes import MAX_DEADBAND_LBF, bounded_int, deadband_lbf, duration_s
from hil.cli.signals import stop_on_signals
from hil.errors import ConfigError
from hil.study.progress import StudyProgress


def _list_of(kind):
    def parse(text: str) -> list:
        try:
            return [kind(part) for part in text.split(",") if part.strip()]
        except argparse.ArgumentTypeError as error:
            raise argparse.ArgumentTypeError(f"in {text!r}: {error}") from None
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a comma-separated list, got {text!r}")\
                from None

    return parse


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("sweep", help="the paper's controller × deadband table")
    add_sweep_arguments(parser)
    parser.add_argument("--json", type=Path, metavar="FILE", help="also write the table as JSON")
    parser.add_argument("--html", type=Path, metavar="FILE",
                        help="also write an HTML report with the summary plot (needs matplotlib)")
    parser.set_defaults(func=_run)


def add_sweep_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--controller", type=_list_of(str), default=None,
                        help="comma-separated controllers (default ma,kf)")
    parser.add_argument("--deadband", type=_list_of(deadband_lbf), default=None,
                        help=f"comma-separated deadbands in lbf, each > 0 and <= "
                        f"{MAX_DEADBAND_LBF:g} (default 7,5,2.5,1.25)")
    parser.add_argument("--seeds", "--cases", dest="seeds", type=bounded_int(1, 100_000),
                        default=None,
                        help="draws (noise seed and sampled parameters) per controller and "
                        "deadband, 1 to 100000 (default 3, or the study file's cases)")
    parser.add_argument("--scenario", default=None,
                        help="scenario name or .toml path (default paper-step)")
    parser.add_argument("--duration", type=duration_s, metavar="S")
    parser.add_argument("--study", type=Path, metavar="FILE",
                        help="a study file: scenario, controllers, deadbands, cases, root seed "
                        "and [uncertainty] distributions (docs/studies.md); options given here "
                        "win over it")
    parser.add_argument("--root-seed", type=bounded_int(0, 2**63 - 1), default=None,
                        metavar="N",
                        help="the seed every case's seed and parameters derive from (default 0)")
    parser.add_argument("--dask", metavar="ADDRESS",
                        help="run on Dask: a scheduler tcp://HOST:PORT, or local[:N] for a "
                        "LocalCluster of N workers (needs the 'cluster' extra)")
    parser.add_argument("--table", type=Path, metavar="FILE.jsonl",
                        help="stream every finished case to this JSON-lines file")
    parser.add_argument("--resume", action="store_true",
                        help="continue the study in --table, running only the cases it lacks")
    # A sweep always runs in simulated time (lock-step is what makes it fast and reproducible);
    # --fast is accepted so the command reads like hil run's.
    parser.add_argument("--fast", action="store_true", default=True,
                        help="simulated time: the only clock a sweep runs in (the default)")
    parser.add_argument("--workers", type=bounded_int(1, 256),
                        help="worker processes, 1 to 256 (default: one per core)")


def render_table(sweep: dict[str, Any], wall_s: float) -> Table:
    """The paper's comparison as a rich table: one row per controller and deadband."""
    from hil.runner.sweep import row_outcome

    table = Table(
        "controller", "band lbf", "verdict", "cycling", "opens", "max/min", "overshoot lbf",
        "RMS lbf", "gas/ideal", "paper",
        title=f"{sweep['scenario']}: {sweep['seeds']} draw(s) per row, {wall_s:.1f} s wall"
        + ("" if sweep.get("complete", True) else
           f" [red]INTERRUPTED: {sweep['cases_finished']} of {sweep['cases_total']} cases[/]"),
        caption="medians across draws, judged on the true plant force", pad_edge=False)
    for row in sweep["rows"]:
        colour = {True: "green", False: "red", None: "yellow"}[row["holds"]]
        verdict = f"[{colour}]{row_outcome(row)}[/]"
        paper = {True: "holds", False: "fails", None: "-"}[row["paper_holds"]]
        agrees = {True: " [green]✓[/]", False: " [red]✗[/]", None: ""}[row["agrees_with_paper"]]
        table.add_row(
            {"ma": "MA", "kf": "KF"}.get(row["controller"], row["controller"]),
            f"±{row['deadband_lbf']:g}", verdict,
            f"{row['limit_cycling_runs']}/{row['runs']}",
            f"{row['median_openings']:.0f}",
            f"{row['median_valves.max_opens_per_min']:.0f}",
            f"{row['median_stability.max_overshoot_lbf']:.2f}",
            f"{row['median_stability.rms_error_lbf']:.2f}",
            f"{row['median_gas.waste_ratio']:.1f}×",
            paper + agrees,
        )
    return table


def _run(args: argparse.Namespace) -> int:
    from hil.runner.sweep import run_sweep
    from hil.study.backends import open_backend

    _resolve(args)
    if args.seeds < 1:
        raise ConfigError(f"got {args.seeds}; expected at least 1", field="--seeds")
    if args.resume and not args.table:
        raise ConfigError("needs --table FILE.jsonl: the study to continue", field="--resume")
    if not args.controller or not args.deadband:
        raise ConfigError("expected at least one controller and one deadband",
                          field="--controller/--deadband")
    if args.workers is not None and args.workers < 1:
        raise ConfigError(f"got {args.workers}; expected at least 1", field="--workers")
    if any(not (d > 0 and math.isfinite(d)) for d in args.deadband):
        raise ConfigError(f"got {args.deadband}; every deadband must be > 0 lbf",
                          field="--deadband")
    from hil.runner.controller import STUB_CONTROLLERS

    unknown = sorted(set(args.controller) - set(STUB_CONTROLLERS))
    if unknown:
        raise ConfigError(f"got {', '.join(unknown)}; a sweep runs the stub controllers ma, kf",
                          field="--controller")
    # A sweep runs the stubs on the virtual bus in simulated time: of the bench config only the
    # limits apply (its bus, clock and controller are a real bench's).
    limits = load_bench_config().file_limits
    console = cli_console()
    start = time.perf_counter()
    progress: list[StudyProgress] = []

    def on_start(total: int, done: list) -> None:
        bar = StudyProgress(total, done=len(done), failed=sum(not r.passed for r in done),
                            console=cli_console(stderr=True), label="sweep")
        progress.append(bar.__enter__())

    def on_result(result) -> None:
        progress[0].update(result)

    backend = open_backend(args.dask, args.workers) if args.dask or args.workers else None
    # SIGTERM and SIGHUP stop a study as Ctrl-C does: what finished is kept and written. Around
    # it, and so from the study's end with no gap, a signal is only recorded: the workers are
    # stopped, the table, --json and --html written whole, then the command exits with the
    # signal's code (raised there, it would kill the command between the writes).
    with stop_on_signals(threading.Event()) as late:
        try:
            with stop_on_signals() as received:
                sweep = run_sweep(args.controller, args.deadband, args.seeds,
                                  scenario=args.scenario, duration_s=args.duration,
                                  workers=args.workers, root_seed=args.root_seed,
                                  uncertainty=args.uncertainty, backend=backend,
                                  table=str(args.table) if args.table else None,
                                  resume=args.resume, on_start=on_start, on_result=on_result,
                                  limits=limits or None)
        finally:
            if progress:
                progress[0].__exit__(None, None, None)
            if backend is not None:
                backend.close()
        code = _write(args, sweep, time.perf_counter() - start, console)
    received = received + late
    if not sweep["complete"]:
        kept = f"; kept in {args.table} (rerun with --resume)" if args.table else ""
        cli_console(stderr=True).print(
            f"hil sweep: interrupted: {sweep['cases_finished']} of {sweep['cases_total']} "
            f"cases finished{kept}", highlight=False)
        return 128 + received[0] if received else EXIT_ABORTED
    if received:
        cli_console(stderr=True).print(
            f"hil sweep: stopped by {signal.Signals(received[0]).name} while writing what "
            "finished (every case did; the files are whole)", highlight=False)
        return 128 + received[0]
    return code


def _write(args: argparse.Namespace, sweep: dict[str, Any], wall: float, console) -> int:
    """Print and write a sweep's results; its exit code were it complete."""
    from hil.runner.recorder import write_json_atomically

    sweep["wall_s"] = wall
    if sweep["rows"]:
        console.print(render_table(sweep, wall))
    errors = [c for c in sweep["cases"] if c["verdict"] == "error"]
    for case in errors[:5]:
        console.print(f"[red]could not run[/] {case['key']}: {case['error']}", highlight=False)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        write_json_atomically(args.json, _json_safe(sweep))
        console.print(f"written: {args.json}")
    if not sweep["complete"]:
        return EXIT_ABORTED
    if getattr(args, "html", None):
        from hil.report import write_sweep_report

        console.print(f"report: {write_sweep_report(sweep, args.html)}")
    return exit_code(sweep["rows"])


def exit_code(rows: list[dict[str, Any]]) -> int:
    """A finished sweep's exit code from its rows: 1 if one disagrees with the paper, else 2 if
    one is undetermined, else 0."""
    if any(r["agrees_with_paper"] is False for r in rows):
        return 1
    # A case in error or inconclusive judged nothing: the study is not done, whatever agrees.
    return 2 if any(r["holds"] is None for r in rows) else 0


def _resolve(args: argparse.Namespace) -> None:
    """Fill what the command line left out from the study file, then the defaults."""
    from hil.study.definition import StudyFile, load_study

    study = load_study(args.study) if getattr(args, "study", None) else StudyFile()
    for name, key, default in (("controller", "controllers", ["ma", "kf"]),
                               ("deadband", "deadbands_lbf", [7.0, 5.0, 2.5, 1.25]),
                               ("seeds", "cases", 3), ("scenario", "scenario", "paper-step"),
                               ("root_seed", "root_seed", 0), ("duration", "duration_s", None)):
        if getattr(args, name, None) is None:
            value = getattr(study, key)
            setattr(args, name, value if value is not None else default)
    args.uncertainty = study.uncertainty
    for name in ("dask", "table"):
        if not hasattr(args, name):
            setattr(args, name, None)
    if not hasattr(args, "resume"):
        args.resume = False


def _json_safe(value: Any) -> Any:
    """JSON has no NaN: a median of nothing measured is null."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_json_safe(v) for v in value]
    return value
