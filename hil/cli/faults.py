"""``hil faults``: the fault catalogue, each kind with its parameters (units in their names,
defaults, allowed ranges), what it does and the checks that must catch it.

Ask for a fault with ``hil run --fault KIND@START[+DURATION][:key=value,...]``, a scenario's
``[[faults]]`` table or ``hil_run(faults=[...])`` in pytest; ``docs/faults.md`` has a worked
example of each.
"""

from __future__ import annotations

import argparse

from hil.cli import console as cli_console
from hil.faults import FaultKind, Param, catalogue


def _bounds(p: Param) -> str:
    parts = []
    if p.ge is not None:
        parts.append(f">= {p.ge:g}")
    if p.le is not None:
        parts.append(f"<= {p.le:g}")
    if p.integer:
        parts.append("whole")
    return f" ({', '.join(parts)})" if parts else ""


def describe(kind: FaultKind) -> list[str]:
    """The lines ``hil faults`` prints for one kind."""
    lines = [kind.name + ("  [real time only]" if kind.realtime_only else ""),
             f"    {kind.doc}"]
    for p in kind.params:
        unit = f" {p.unit}" if p.unit else ""
        lines.append(f"    {p.name} = {p.default:g}{unit}{_bounds(p)}: {p.doc}")
    if not kind.params:
        lines.append("    (no parameters)")
    if kind.exercises:
        lines.append(f"    checks: {', '.join(kind.exercises)}")
    return lines


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "faults", help="list the fault kinds --fault and [[faults]] take",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("kind", nargs="*", help="only these kinds (or seams: sensor, valve, "
                        "bus, ...)")
    parser.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    console = cli_console(highlight=False)
    kinds = list(catalogue().values())
    if args.kind:
        wanted = set(args.kind)
        kinds = [k for k in kinds if k.name in wanted or k.name.split(".")[0] in wanted]
        if not kinds:
            from hil.errors import ConfigError

            raise ConfigError(f"no fault kind or seam {', '.join(args.kind)}; `hil faults` "
                              "lists them all")
    seam = None
    for kind in kinds:
        if kind.name.split(".")[0] != seam:
            seam = kind.name.split(".")[0]
            console.print(f"[bold]{seam}[/]")
        for line in describe(kind):
            console.print(line, markup=False)
    console.print(f"{len(kinds)} kinds. Use: hil run --fault KIND@START[+DURATION][:k=v,...]",
                  markup=False)
    return 0
