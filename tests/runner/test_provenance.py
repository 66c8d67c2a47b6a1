"""Who sent what (issue 13): frames on the bench's own IDs that it did not send are foreign, and
ValveCmds that answer no LoadCell are unsolicited; both are applied or seen as they were, and
both are reported by a check of their own, never counted as the bench's frames or as the
controller's answers. Real nodes on python-can virtual buses (``misbehaving.py``)."""

from __future__ import annotations

import json
import time
import uuid

import can
import misbehaving
import pytest

from firmware_stub.node import ControllerNode
from hil.checks import Outcome, Verdict
from hil.errors import ControllerError
from hil.recorded import load, load_bus_log
from hil.runner.run import RunOptions, run_bench


def channel() -> str:
    return f"prov-{uuid.uuid4().hex[:8]}"


def checks_of(measurements) -> dict:
    return {m.name: m for m in measurements}


def assert_the_third_node_is_named_not_the_controller(result, attacks: int, *,
                                                      lock_step: bool = True) -> None:
    unsolicited = result.check("bus.unsolicited_commands")
    assert unsolicited.outcome is Outcome.FAIL, result.summary()
    # Every attack frame that reached the bench before the run ended, and nothing else.
    assert attacks - 1 <= unsolicited.value <= attacks, (unsolicited.value, attacks)
    assert unsolicited.extra["watchdog_with_a_valve_open"] == unsolicited.value
    assert "answered no LoadCell" in unsolicited.detail
    assert "controller under test or another node" in unsolicited.detail
    # The controller under test did its part: every LoadCell answered (in lock-step; in real
    # time a loaded machine may make a thread's reply late), nothing mismatched.
    if lock_step:
        assert result.check("timing.missed_replies").value == 0, result.summary()
    assert result.check("timing.counter_mismatches").value == 0, result.summary()
    assert result.check("controller.failures").outcome is Outcome.PASS, result.summary()
    assert result.verdict is not Verdict.PASS
    summary = result.summary()
    assert "bus.unsolicited_commands" in summary
    opens = result.check("valves.max_opens_per_min")
    if opens.outcome is Outcome.FAIL:  # the wear shows, and says whose commands caused it
        assert "answered no LoadCell" in opens.detail, opens.detail
    # The record says which valve changes the unsolicited commands made.
    record = result.loop.record
    assert 0 < record.valve_unsolicited.sum() <= unsolicited.value
    assert record.valve_fill[record.valve_unsolicited].all()


def test_a_third_node_opening_fill_with_mode_watchdog_in_a_fast_run_is_reported(tmp_path):
    ch = channel()
    with misbehaving.WatchdogFiller(ch, every=10) as node:
        result = run_bench(RunOptions(controller="kf", bus=f"virtual:{ch}", duration_s=30,
                                      seed=1, out_dir=tmp_path))
    assert_the_third_node_is_named_not_the_controller(result, node.sent)
    # hil check of the folder gives the same checks, the unsolicited events included.
    again = checks_of(load(tmp_path).judge()[0])
    for name in ("bus.unsolicited_commands", "bus.foreign_frames", "valves.max_opens_per_min"):
        ran = result.check(name)
        assert (again[name].value, again[name].outcome, again[name].detail) == (
            ran.value, ran.outcome, ran.detail), name
    # A bystander reading the bus log sees the same commands answer nothing.
    seen = checks_of(load_bus_log(tmp_path / "bus.blf").judge()[0])
    assert seen["bus.unsolicited_commands"].value == result.check(
        "bus.unsolicited_commands").value


@pytest.mark.wallclock
def test_a_third_node_opening_fill_with_mode_watchdog_in_real_time_is_reported():
    ch = channel()
    with misbehaving.WatchdogFiller(ch, every=5) as node:
        result = run_bench(RunOptions(controller="ma", bus=f"virtual:{ch}", duration_s=4,
                                      fast=False, seed=1))
    if result.verdict is Verdict.INCONCLUSIVE:
        pytest.skip(f"the machine was too loaded for real time: {result.summary()}")
    assert_the_third_node_is_named_not_the_controller(result, node.sent, lock_step=False)


def test_a_second_loadcell_sender_is_foreign_and_named_in_the_failure(tmp_path):
    ch = channel()
    with misbehaving.SecondLoadCell(ch) as node:
        result = run_bench(RunOptions(controller="kf", bus=f"virtual:{ch}", duration_s=20,
                                      seed=1, out_dir=tmp_path))
    foreign = result.check("bus.foreign_frames")
    assert foreign.outcome is Outcome.FAIL, result.summary()
    assert 10 <= foreign.value <= node.sent
    assert foreign.extra == {"LoadCell": foreign.value}
    assert "another sender on the bench's own IDs" in foreign.detail
    # Not counted as the bench's own frames looped back (the virtual bus loops nothing back).
    assert result.loop.own_frames_seen == 0
    # The controller, fed two counter sequences, rejects most of the bench's: the failures
    # that follow say why, rather than blaming the controller alone.
    missed = result.check("timing.missed_replies")
    assert missed.outcome is Outcome.FAIL, result.summary()
    assert "LoadCell frames from another sender" in missed.detail, missed.detail
    failures = result.check("controller.failures")
    if failures.outcome is Outcome.FAIL:  # stopped answering: 10 missed in a row
        assert "LoadCell frames from another sender" in failures.detail, failures.detail
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["record"]["foreign_frames"] == {"LoadCell": foreign.value}
    assert checks_of(load(tmp_path).judge()[0])["bus.foreign_frames"].value == foreign.value
    # A bystander, who cannot know what the bench sent, sees counters out of sequence.
    seen = checks_of(load_bus_log(tmp_path / "bus.blf").judge()[0])["bus.foreign_frames"]
    assert seen.outcome is Outcome.FAIL and seen.value >= 10


def test_a_second_loadcell_sender_from_the_start_aborts_fast_naming_it():
    ch = channel()
    stub_bus = can.Bus(interface="virtual", channel=ch)
    # A long watchdog: a controller that trips takes any counter next, which is not the case.
    stub = ControllerNode(stub_bus, controller="kf", watchdog_s=30.0).start()
    try:
        # The controller's first frame is the other sender's, and one of its comes after each
        # of the bench's: the controller accepts none of the bench's (out of sequence).
        with misbehaving.SecondLoadCell(ch, counter=200, first=True), \
                pytest.raises(ControllerError) as caught:
            time.sleep(0.2)  # the controller has taken the other sender's frame
            run_bench(RunOptions(controller="external", bus=f"virtual:{ch}", duration_s=20,
                                 reply_timeout_s=0.05))
    finally:
        stub.stop()
        stub_bus.shutdown()
    message = str(caught.value)
    assert "LoadCell frames from another sender" in message, message
    assert "reply contract" in message  # what the bench needed
    assert "Is the controller on this bus" not in message


@pytest.mark.parametrize(("node", "kind", "why"), [
    (misbehaving.BadCrcReplies, "crc", "CRC byte 7"),
    (misbehaving.ExtendedIdReplies, "unknown_id", "extended (29-bit) ID"),
])
def test_replies_that_are_all_rejected_say_so_in_the_fast_error(node, kind, why):
    ch = channel()
    with node(ch), pytest.raises(ControllerError) as caught:
        run_bench(RunOptions(controller="external", bus=f"virtual:{ch}", duration_s=30,
                             reply_timeout_s=0.05))
    message = str(caught.value)
    assert f"the bench rejected ({kind}: " in message, message
    assert why in message, message
    assert "Is the controller on this bus" not in message


def test_a_folder_written_before_provenance_has_it_unknown_not_zero(tmp_path):
    run_bench(RunOptions(controller="kf", duration_s=30, seed=2, out_dir=tmp_path))
    path = tmp_path / "report.json"
    report = json.loads(path.read_text())
    for key in ("foreign_frames", "unsolicited_commands", "unsolicited_valve_events"):
        del report["record"][key]
    del report["files"]  # as a report from before digests: not this change's business
    path.write_text(json.dumps(report))
    recorded = load(tmp_path)
    measurements, _ = recorded.judge()
    by_name = checks_of(measurements)
    for name in ("bus.foreign_frames", "bus.unsolicited_commands"):
        assert by_name[name].outcome is Outcome.INFO and by_name[name].value != 0, name
        assert "not known" in by_name[name].detail
    assert any("unknown (not 0)" in note for note in recorded.notes), recorded.notes
