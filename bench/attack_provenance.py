"""Foreign and unsolicited frames against the bench (issue 13): what verdict each case gets.

Runs each case once on python-can virtual buses, with the misbehaving nodes of
``tests/runner/misbehaving.py`` beside the controller, and prints the verdict, the checks that
failed and the counts that say who sent what. Run it with any commit's ``hil`` installed (a
commit without the provenance checks prints ``-`` for them):

    .venv/bin/python bench/attack_provenance.py
"""

from __future__ import annotations

import sys
import time
import uuid
from pathlib import Path

import can

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "runner"))

import misbehaving

from firmware_stub.node import ControllerNode
from hil.errors import ControllerError
from hil.runner.run import RunOptions, run_bench


def _value(result, name: str) -> str:
    try:
        return f"{result.check(name).value:g}"
    except KeyError:
        return "-"


def _run(name: str, node, options: RunOptions) -> None:
    try:
        with node:
            result = run_bench(options)
    except ControllerError as error:
        print(f"{name}: error: {error}")
        return
    failed = ", ".join(m.name for m in result.failures()) or "none"
    print(f"{name}: verdict {result.verdict.value}; failed: {failed}; "
          f"timing.counter_mismatches {_value(result, 'timing.counter_mismatches')}, "
          f"bus.unsolicited_commands {_value(result, 'bus.unsolicited_commands')}, "
          f"bus.foreign_frames {_value(result, 'bus.foreign_frames')}, "
          f"valves.max_opens_per_min {_value(result, 'valves.max_opens_per_min')}")
    for m in result.failures():
        if m.name in ("controller.failures", "timing.missed_replies"):
            print(f"    {m.summary()}")


def main() -> None:
    def ch() -> str:
        return f"attack-{uuid.uuid4().hex[:8]}"

    for every in (300, 10):
        c = ch()
        _run(f"fast kf 60 s, a third node: Fill=1 Mode WATCHDOG after every {every}th LoadCell",
             misbehaving.WatchdogFiller(c, every=every),
             RunOptions(controller="kf", bus=f"virtual:{c}", duration_s=60, seed=1))
    c = ch()
    _run("real time ma 10 s, a third node: Fill=1 Mode WATCHDOG after every 5th LoadCell",
         misbehaving.WatchdogFiller(c, every=5),
         RunOptions(controller="ma", bus=f"virtual:{c}", duration_s=10, fast=False, seed=1))
    c = ch()
    _run("fast kf 30 s, a second LoadCell sender answering each of the bench's",
         misbehaving.SecondLoadCell(c),
         RunOptions(controller="kf", bus=f"virtual:{c}", duration_s=30, seed=1))
    c = ch()
    bus = can.Bus(interface="virtual", channel=c)
    stub = ControllerNode(bus, controller="kf", watchdog_s=30.0).start()
    node = misbehaving.SecondLoadCell(c, counter=200, first=True)
    time.sleep(0.2)
    try:
        _run("fast, a second LoadCell sender that the controller heard first", node,
             RunOptions(controller="external", bus=f"virtual:{c}", duration_s=30,
                        reply_timeout_s=0.05))
    finally:
        stub.stop()
        bus.shutdown()
    for cls in (misbehaving.BadCrcReplies, misbehaving.ExtendedIdReplies):
        c = ch()
        _run(f"fast, a controller whose replies are all rejected ({cls.__name__})", cls(c),
             RunOptions(controller="external", bus=f"virtual:{c}", duration_s=30,
                        reply_timeout_s=0.05))


if __name__ == "__main__":
    main()
