"""A bus that cannot count the frames it drops before the bench reads them (slcan, vendor
drivers) says so: ``bus.receive_dropped_frames`` is reported not judged, with why, in the
checks, ``report.json``'s ``record.not_judged``, ``hil check`` and the run's summary, where a
missing line would read as nothing lost. It does not make the run inconclusive."""

from __future__ import annotations

import io
import json

import can
import pytest
from rich.console import Console

from hil.bus.drops import DropCounter, can_lose_silently
from hil.bus.lockstep import LockstepBus
from hil.checks import JUDGED_HOLD_CHECK, RECEIVE_DROPPED_CHECK
from hil.checks.measurement import Outcome
from hil.cli.run import print_result
from hil.protocol import load_codec
from hil.recorded import load, not_judged
from hil.runner.run import RunOptions, run_bench


@pytest.fixture(scope="module")
def slcan_run(tmp_path_factory):
    """A fast run with the stub as a process behind a real slcan adapter on a pty."""
    out = tmp_path_factory.mktemp("slcan")
    # Lowered on purpose: 1 s cannot judge stability; this test is about the bus.
    result = run_bench(RunOptions(controller="kf", bus="slcan-pty", duration_s=1.0,
                                  out_dir=out, limits={JUDGED_HOLD_CHECK: 1.0}))
    return result, out


def _is_unjudged_with_why(m):
    assert m.outcome is Outcome.INFO and not m.judged, m
    assert "cannot tell whether frames were dropped" in m.detail and "(slcan)" in m.detail


def test_the_run_says_its_bus_cannot_count_drops(slcan_run):
    result, out = slcan_run
    assert result.report["bus"]["spec"].startswith("slcan:/dev/pts/")
    assert result.loop.receive_dropped is None  # the bus cannot count them
    _is_unjudged_with_why(result.check(RECEIVE_DROPPED_CHECK))
    report = json.loads((out / "report.json").read_text())
    assert "cannot tell" in report["record"]["not_judged"][RECEIVE_DROPPED_CHECK]
    shown = {c["name"]: c for c in report["checks"]}[RECEIVE_DROPPED_CHECK]
    assert shown["outcome"] == "info" and shown["value"] is None
    # Visible, not a verdict: the run is judged on the rest as before.
    assert result.verdict.value == report["verdict"]
    console = Console(file=io.StringIO(), width=200)
    print_result(console, result)
    text = console.file.getvalue()
    assert "not judged bus.receive_dropped_frames" in " ".join(text.split())


def test_hil_check_of_the_folder_says_so_too(slcan_run):
    _, out = slcan_run
    measurements, _ = load(out).judge()
    missing = {m.name: m for m in not_judged(measurements)}
    _is_unjudged_with_why(missing[RECEIVE_DROPPED_CHECK])


def test_an_in_process_bus_loses_nothing_and_says_nothing():
    result = run_bench(RunOptions(duration_s=1.0, limits={JUDGED_HOLD_CHECK: 1.0}))
    assert RECEIVE_DROPPED_CHECK not in result.loop.record.not_judged
    assert RECEIVE_DROPPED_CHECK not in {m.name for m in result.measurements}


def test_which_buses_can_lose_frames_uncounted(tmp_path):
    from hil.faults import FaultSchedule
    from hil.faults.bus import FaultBus

    virtual = can.Bus(interface="virtual", channel=f"drops-{id(tmp_path)}")
    lockstep = LockstepBus()
    try:
        assert not can_lose_silently(virtual) and not can_lose_silently(lockstep)
        assert DropCounter(virtual).unjudged() == {}
        # Wrapped by the bench's fault seam, still the virtual bus underneath.
        assert not can_lose_silently(FaultBus(virtual, FaultSchedule(), load_codec()))
    finally:
        virtual.shutdown()
        lockstep.shutdown()


def test_a_watch_on_slcan_says_so_too():
    """``hil watch``'s observer on python-can's slcan driver over a real pty."""
    from firmware_stub.slcan_device import SlcanPtyBus
    from hil.bus.open import open_bus
    from hil.observer import BusObserver

    device = SlcanPtyBus()
    try:
        host = open_bus(f"slcan:{device.device_path}@500000")
        try:
            observer = BusObserver()
            observer.count_drops(host)
            assert can_lose_silently(host)
            observer.close_drops()
        finally:
            host.shutdown()
    finally:
        device.shutdown()
    assert observer.receive_dropped is None  # not counted: no bus.receive_dropped_frames figure
    # What hil watch judges: the record says why instead (evaluate shows it not judged).
    assert "cannot tell whether frames were dropped" in \
        observer.record().not_judged[RECEIVE_DROPPED_CHECK]
