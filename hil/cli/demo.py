"""``hil demo``: the embedded default run of the README's quick start."""

from __future__ import annotations

import argparse


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("demo", help="run the embedded default experiment")
    parser.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    print("vbs-hil demo: nothing here yet")
    return 0
