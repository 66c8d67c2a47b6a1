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

from hil.cli import console as cli_console
from hil.cli import exit_code
from hil.errors import ConfigError
from hil.files import read_text, writable_file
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
    console = cli_console()
    path: Path = args.path
    if args.out is not None:
        writable_file(args.out, "--out")
    if path.suffix == ".json" and not path.is_dir():
        try:
            sweep = json.loads(read_text(path, "a sweep's JSON (hil sweep --json)"))
        except (json.JSONDecodeError, RecursionError) as error:
            raise ConfigError(f"not valid JSON: {error}", source=str(path)) from None
        if not isinstance(sweep, dict) or "rows" not in sweep:
            raise ConfigError("not a sweep's JSON (no 'rows'); for a run, give its folder",
                              source=str(path))
        _check_sweep(sweep, str(path))
        try:
            out = write_sweep_report(sweep, args.out or path.with_suffix(".html"))
        except (KeyError, TypeError, ValueError, AttributeError, IndexError) as error:
            # What the rows hold beyond the checked keys is the sweep's own business: a field
            # of the wrong type is the file's fault, said as such.
            raise ConfigError(f"not a sweep's JSON as hil sweep --json writes it "
                              f"({type(error).__name__}: {error})", source=str(path)) from None
        console.print(f"report: {out} (open it in a browser; it needs no network)",
                      highlight=False)
        return 0
    out, verdict = judge_and_write_run_report(path, args.out)
    console.print(f"report: {out} (open it in a browser; it needs no network)", highlight=False)
    colour = {"pass": "green", "fail": "red"}.get(verdict.value, "yellow")
    console.print(f"verdict: [bold {colour}]{verdict.value}[/] (judged now from {path})",
                  highlight=False)
    return exit_code(verdict)


def _check_sweep(sweep: dict, source: str) -> None:
    """The shape the plots rely on: ``rows`` a list of objects, each naming its controller and
    deadband."""
    rows = sweep["rows"]
    if not isinstance(rows, list) or not rows:
        raise ConfigError(f"got rows = {str(rows)[:40]!r}; expected a non-empty list of rows "
                          "(a sweep's JSON from hil sweep --json)", source=source, field="rows")
    for i, row in enumerate(rows):
        ok = (isinstance(row, dict) and isinstance(row.get("controller"), str)
              and isinstance(row.get("deadband_lbf"), int | float)
              and not isinstance(row.get("deadband_lbf"), bool))
        if not ok:
            raise ConfigError("expected an object with controller (a string) and deadband_lbf "
                              "(a number), as in a sweep's JSON", source=source,
                              field=f"rows[{i}]")
