"""``hil report PATH``: the static HTML report (checks and plots) of a run folder, a bus log or a
sweep's JSON (``hil sweep --json``). It opens in any browser without a network: the images are
embedded, there is no script and no link out. Needs matplotlib (the ``plot`` extra).

A run folder or bus log is judged again from its files (as ``hil check`` does): the page and the
line printed carry the verdict judged now, never the one stored in ``report.json``, and the exit
code is that verdict's, as ``hil check``'s: 0 pass, 1 fail, 2 inconclusive, 3 usage or file
error, 4 incomplete (the run did not finish), 130 aborted. A sweep's report exits 0."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from rich.console import Console

from hil.cli import exit_code
from hil.errors import ConfigError
from hil.report import REPORT_HTML, judge_and_write_run_report, write_sweep_report


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "report", help="HTML report with plots of a run folder, bus log or sweep JSON",
        description=__doc__)
    parser.add_argument("path", type=Path, metavar="DIR_OR_FILE",
                        help="a run folder, a bus log, or a sweep's JSON from `hil sweep --json`")
    parser.add_argument("--out", type=Path, metavar="FILE",
                        help=f"where to write it (default DIR/{REPORT_HTML}, or FILE.html)")
    parser.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    console = Console()
    path: Path = args.path
    if path.is_file() and path.suffix == ".json":
        try:
            sweep = json.loads(path.read_text())
        except json.JSONDecodeError as error:
            raise ConfigError(f"not valid JSON: {error}", source=str(path)) from None
        if not isinstance(sweep, dict) or "rows" not in sweep:
            raise ConfigError("not a sweep's JSON (no 'rows'); for a run, give its folder",
                              source=str(path))
        out = write_sweep_report(sweep, args.out or path.with_suffix(".html"))
        console.print(f"report: {out} (open it in a browser; it needs no network)",
                      highlight=False)
        return 0
    out, verdict = judge_and_write_run_report(path, args.out)
    console.print(f"report: {out} (open it in a browser; it needs no network)", highlight=False)
    colour = {"pass": "green", "fail": "red"}.get(verdict.value, "yellow")
    console.print(f"verdict: [bold {colour}]{verdict.value}[/] (judged now from {path})",
                  highlight=False)
    return exit_code(verdict)
