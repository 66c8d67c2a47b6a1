"""The fault matrix: every kind of the catalogue once against one controller, as a table.

``python -m hil.faults.matrix [--controller kf] [--kind bus.drop ...]`` runs paper-step for
120 s with one window per kind at 53 s (the stub is filling then, so a valve is open when the
fault begins) for 3 s, with the kind's defaults, and prints a Markdown table: the fault, the
verdict, the checks that failed, ``safety.watchdog_close_s``, ``faults.recovery_s`` and what
the bus seam counted.

Sensor, valve, supply, chamber and bus kinds run in ``--fast`` on the in-process bus;
controller kinds need the stub as a process (``slcan-pty``); kinds that can only be played in
real time, or that this machine's buses cannot play (``bus.error_frames``), are listed with
why, not run.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass

from hil.errors import HilError
from hil.faults.catalogue import catalogue
from hil.faults.parse import make_window
from hil.faults.schedule import FaultSchedule

START_S = 53.0
DURATION_S = 3.0
RUN_S = 120.0


@dataclass
class Row:
    """One kind's run: what failed and what the seam counted (``note`` if it did not run)."""

    kind: str
    verdict: str = ""
    failed: tuple[str, ...] = ()
    watchdog_close_s: float | None = None
    counts: dict | None = None
    recovery_s: float | None = None
    note: str = ""


def seam_kinds() -> list[str]:
    """Every kind, in catalogue order (the data flow's: sensor, plant, bus, controller)."""
    return list(catalogue())


def run_kind(kind: str, controller: str = "kf", seed: int = 0) -> Row:
    """Run one kind's window against ``controller``; a kind this bench cannot play here is a row
    with a note."""
    from hil.faults.bus import check_seams
    from hil.runner.run import RunOptions, run_bench

    spec = catalogue()[kind]
    window = make_window(kind, START_S, DURATION_S, {})
    bus = "slcan-pty" if kind.startswith("controller.") else None
    if spec.realtime_only:
        try:
            check_seams(FaultSchedule((window,)), bus, controller, fast=False)
        except HilError as error:
            return Row(kind, note=f"refused: {error}")
        return Row(kind, note="real time only: see tests/runner/test_controller_faults.py")
    try:
        result = run_bench(RunOptions(controller=controller, duration_s=RUN_S, seed=seed,
                                      bus=bus, faults=FaultSchedule((window,))))
    except HilError as error:
        return Row(kind, note=str(error))
    check = result.check("safety.watchdog_close_s")
    recovery = result.check("faults.recovery_s").value
    return Row(kind, result.verdict.value, tuple(m.name for m in result.failures()),
               check.value if check.extra.get("gaps") else None,
               result.report["bus"].get("faults", {}),
               recovery if recovery == recovery else None)


def table(rows: list[Row]) -> str:
    """The rows as a Markdown table."""
    lines = ["| fault | verdict | checks failed | watchdog close (s) | recovery (s) "
             "| seam counted |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        if r.note:
            lines.append(f"| `{r.kind}` | not run | {r.note} | | | |")
            continue
        close = "" if r.watchdog_close_s is None else f"{r.watchdog_close_s:.2f}"
        recovery = "" if r.recovery_s is None else f"{r.recovery_s:.1f}"
        counts = ", ".join(f"{k}: {v}" for k, v in (r.counts or {}).items())
        failed = ", ".join(f"`{n}`" for n in r.failed) or "none"
        lines.append(f"| `{r.kind}` | {r.verdict} | {failed} | {close} | {recovery} "
                     f"| {counts} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hil.faults.matrix", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--controller", choices=["kf", "ma"], default="kf")
    parser.add_argument("--kind", action="append", help="only this kind (repeatable)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    kinds = args.kind or seam_kinds()
    unknown = [k for k in kinds if k not in seam_kinds()]
    if unknown:
        print(f"error: not a fault kind (hil faults lists them): {', '.join(unknown)}",
              file=sys.stderr)
        return 3
    rows = [run_kind(k, args.controller, args.seed) for k in kinds]
    print(f"{args.controller}, paper-step {RUN_S:g} s, each fault at {START_S:g} s for "
          f"{DURATION_S:g} s with its defaults, seed {args.seed}\n")
    print(table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
