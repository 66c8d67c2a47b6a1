"""``hil demo``: the README's quick start on the embedded default.

Runs the paper's experiment end to end: both stub controllers at the paper's four deadbands, each
a closed loop over the in-process virtual CAN bus in simulated time, judged on the true plant
force, and prints the paper's table.
"""

from __future__ import annotations

import argparse

from hil.cli import sweep


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "demo", help="the paper's experiment on the embedded default (virtual bus, stubs)")
    sweep.add_sweep_arguments(parser)
    parser.add_argument("--json", type=str, default=None, help=argparse.SUPPRESS)
    parser.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from hil.cli import console

    console().print(
        "[bold]vbs-hil demo[/]: the paper's 30 lbf square-wave experiment (315 s at 20 ft) "
        "for the moving-average and Kalman controllers at ±7, ±5, ±2.5 and ±1.25 lbf, over "
        "the in-process virtual CAN bus in simulated time.", highlight=False)
    if args.json:
        from pathlib import Path

        args.json = Path(args.json)
    return sweep._run(args)
