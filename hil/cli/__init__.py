"""The ``hil`` command line: one module per subcommand, each exposing ``add_subparser``."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import Any

from hil.errors import HilError

#: Exit codes, shared by every subcommand: 0 pass, 1 fail, 2 inconclusive, 3 usage or setup
#: error, 4 incomplete (a recorded run that did not finish), 130 aborted (Ctrl-C; ``hil run``
#: exits 143 for SIGTERM and 129 for SIGHUP, the shell's 128 + signal).
EXIT_PASS, EXIT_FAIL, EXIT_INCONCLUSIVE, EXIT_USAGE, EXIT_ABORTED = 0, 1, 2, 3, 130
EXIT_INCOMPLETE = 4


def exit_code(verdict) -> int:
    """The exit code of a verdict (``hil.checks.Verdict``), the same for every subcommand."""
    return {"pass": EXIT_PASS, "fail": EXIT_FAIL, "inconclusive": EXIT_INCONCLUSIVE,
            "aborted": EXIT_ABORTED, "incomplete": EXIT_INCOMPLETE}[verdict.value]


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error exits 3: 2 means "inconclusive" to whoever reads the code."""

    def error(self, message: str):  # type: ignore[override]
        self.print_usage(sys.stderr)
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


#: Width of tables printed into a pipe or CI log (a terminal's own width is used otherwise).
PIPE_WIDTH = 120


def console(**options: Any):
    """The subcommands' rich Console: in a terminal, its width; into a pipe or a CI log, lines
    are never wrapped (a progress line stays one line for grep) and tables get
    :data:`PIPE_WIDTH` columns instead of rich's default 80. ``options`` go to rich's Console
    as they are (``stderr=True``, ``highlight=False``)."""
    from rich.console import Console

    out = Console(**options)
    if out.is_terminal:
        return out
    return Console(width=PIPE_WIDTH, soft_wrap=True, **options)


def _subcommand_modules() -> list[str]:
    return ["run", "sweep", "tune", "demo", "watch", "check", "replay", "report", "devices",
            "faults", "config"]


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The top-level parser with every subcommand registered, or only ``only`` if it is one.

    A command line that names its subcommand needs that one's module alone: the others import
    what ``hil run`` does not use (a fast run's whole process is a third of a second).
    """
    import importlib

    parser = _Parser(prog="hil", description=__doc__)
    parser.add_argument("--version", action=_VersionAction)
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    names = _subcommand_modules()
    for name in [only] if only in names else names:
        importlib.import_module(f"hil.cli.{name}").add_subparser(subparsers)
    return parser


def _named_subcommand(argv: Sequence[str]) -> str | None:
    """The subcommand ``argv`` names first, if its first word is one (else None: all of them
    are registered, so that help and a mistyped name read as always)."""
    return argv[0] if argv and argv[0] in _subcommand_modules() else None


class _VersionAction(argparse.Action):
    """``--version``, looked up only when asked for: reading the installed package's metadata
    is a cost every other command line would pay at start-up."""

    def __init__(self, option_strings: Sequence[str], dest: str = argparse.SUPPRESS,
                 default: Any = argparse.SUPPRESS,
                 help: str = "show program's version number and exit"):
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        print(f"{parser.prog} {_version()}")
        parser.exit()


def _version() -> str:
    """The installed vbs-hil's version (the source tree's, if it is not installed)."""
    from importlib import metadata

    try:
        return metadata.version("vbs-hil")
    except metadata.PackageNotFoundError:
        return "unknown (not installed: pip install -e .)"


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``hil`` console script."""
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(_named_subcommand(argv))
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return EXIT_USAGE
    try:
        return int(args.func(args) or 0)
    except HilError as error:
        print(f"hil {args.command}: error: {error}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"hil {args.command}: interrupted", file=sys.stderr)
        return EXIT_ABORTED


if __name__ == "__main__":
    sys.exit(main())
