"""``hil sweep``: the paper's table, every controller at every deadband over several seeds."""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.table import Table

from hil.benchconfig import load_bench_config
from hil.cli.argtypes import MAX_DEADBAND_LBF, bounded_int, deadband_lbf, duration_s
from hil.errors import ConfigError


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
    parser.add_argument("--controller", type=_list_of(str), default=["ma", "kf"],
                        help="comma-separated controllers (default ma,kf)")
    parser.add_argument("--deadband", type=_list_of(deadband_lbf),
                        default=[7.0, 5.0, 2.5, 1.25],
                        help=f"comma-separated deadbands in lbf, each > 0 and <= "
                        f"{MAX_DEADBAND_LBF:g} (default 7,5,2.5,1.25)")
    parser.add_argument("--seeds", type=bounded_int(1, 1000), default=3,
                        help="seeds per case, 1 to 1000 (default 3)")
    parser.add_argument("--scenario", default="paper-step")
    parser.add_argument("--duration", type=duration_s, metavar="S")
    # A sweep always runs in simulated time (lock-step is what makes it fast and reproducible);
    # --fast is accepted so the command reads like hil run's.
    parser.add_argument("--fast", action="store_true", default=True,
                        help="simulated time: the only clock a sweep runs in (the default)")
    parser.add_argument("--workers", type=bounded_int(1, 256),
                        help="worker processes, 1 to 256 (default: one per core)")


def render_table(sweep: dict[str, Any], wall_s: float) -> Table:
    """The paper's comparison as a rich table: one row per controller and deadband."""
    table = Table(
        "controller", "band lbf", "verdict", "cycling", "opens", "max/min", "overshoot lbf",
        "RMS lbf", "gas/ideal", "paper",
        title=f"{sweep['scenario']}: {sweep['seeds']} seed(s) per row, {wall_s:.1f} s wall",
        caption="medians across seeds, judged on the true plant force", pad_edge=False)
    for row in sweep["rows"]:
        verdict = (f"[green]holds {row['passed']}/{row['runs']}[/]" if row["holds"]
                   else f"[red]fails {row['runs'] - row['passed']}/{row['runs']}[/]")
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

    if args.seeds < 1:
        raise ConfigError(f"got {args.seeds}; expected at least 1", field="--seeds")
    if not args.controller or not args.deadband:
        raise ConfigError("expected at least one controller and one deadband",
                          field="--controller/--deadband")
    if args.workers is not None and args.workers < 1:
        raise ConfigError(f"got {args.workers}; expected at least 1", field="--workers")
    if any(not (d > 0 and math.isfinite(d)) for d in args.deadband):
        raise ConfigError(f"got {args.deadband}; every deadband must be > 0 lbf",
                          field="--deadband")
    unknown = sorted(set(args.controller) - {"ma", "kf"})
    if unknown:
        raise ConfigError(f"got {', '.join(unknown)}; a sweep runs the stub controllers ma, kf",
                          field="--controller")
    # A sweep runs the stubs on the virtual bus in simulated time: of the bench config only the
    # limits apply (its bus, clock and controller are a real bench's).
    limits = load_bench_config().limits
    console = Console()
    if not console.is_terminal:  # a pipe or CI log: don't squeeze the table into 80 columns
        console = Console(width=120)
    start = time.perf_counter()
    sweep = run_sweep(args.controller, args.deadband, args.seeds, scenario=args.scenario,
                      duration_s=args.duration, workers=args.workers,
                      **({"limits": limits} if limits else {}))
    wall = time.perf_counter() - start
    sweep["wall_s"] = wall
    console.print(render_table(sweep, wall))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(sweep, indent=2, allow_nan=False) + "\n")
        console.print(f"written: {args.json}")
    if getattr(args, "html", None):
        from hil.report import write_sweep_report

        console.print(f"report: {write_sweep_report(sweep, args.html)}")
    disagree = [r for r in sweep["rows"] if r["agrees_with_paper"] is False]
    return 1 if disagree else 0
