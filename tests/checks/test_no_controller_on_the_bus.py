"""Under the event reply contract no reply is owed, so a run in which no ValveCmd and no
ControllerStatus came cannot tell a controller holding its valves from no controller at all:
``controller.failures`` says so, judged on the record, so ``hil check`` of the run's folder and
of its bus log agree with the live run."""

from __future__ import annotations

import numpy as np
import pytest

from hil.checks import JUDGED_HOLD_CHECK, Verdict, evaluate
from hil.checks.controller import NO_CONTROLLER
from hil.paths import fixtures_dir
from hil.protocol import load_codec
from hil.recorded import load
from tests.checks.test_checks import record


def _event_mapping_without_status(tmp_path):
    text = (fixtures_dir() / "vbs.toml").read_text().replace('reply = "echo"', 'reply = "event"')
    path = tmp_path / "event-no-status.toml"
    path.write_text(text[:text.index("[status]")])
    return path


@pytest.fixture(scope="module")
def nobody(tmp_path_factory):
    """A real-time run under the event contract with an external controller nobody plays: a
    hold at the vehicle's own force is in band with no controller at all."""
    from hil.runner.run import RunOptions, run_bench

    tmp = tmp_path_factory.mktemp("nobody")
    mapping = _event_mapping_without_status(tmp)
    hold = tmp / "hold.toml"
    hold.write_text('duration_s = 1.5\ndeadband_lbf = 5.0\n[setpoint]\nkind = "steps"\n'
                    'steps = [[0.0, 45.0]]\n')
    result = run_bench(RunOptions(
        scenario=hold, controller="external", fast=False, bus=f"virtual:nobody-{id(tmp)}",
        mapping=mapping, out_dir=tmp / "run",
        # Lowered on purpose: 1.5 s is too short to judge stability, which would make the run
        # inconclusive whatever else; this test is about the controller that is not there.
        limits={JUDGED_HOLD_CHECK: 1.0}))
    return result, tmp / "run", mapping


def _assert_nobody_there(measurements, outcome):
    failures = {m.name: m for m in measurements}["controller.failures"]
    assert failures.judged and not failures.passed, failures
    assert "nothing shows a controller" in failures.detail
    assert failures.value == 1
    # Fail, or inconclusive if the loaded machine made the bench late; never a pass.
    assert outcome in (Verdict.FAIL, Verdict.INCONCLUSIVE)


def test_the_live_run_does_not_pass(nobody):
    result, _, _ = nobody
    _assert_nobody_there(result.measurements, result.verdict)
    # Judged on the record, not recorded by the loop: the report's own list stays the loop's.
    assert result.report["controller_failures"] == []


def test_hil_check_of_the_run_folder_does_not_pass(nobody):
    _, folder, _ = nobody
    _assert_nobody_there(*load(folder).judge())


def test_hil_check_of_the_bus_log_does_not_pass(nobody):
    _, folder, mapping = nobody
    recorded = load(folder / "bus.blf", load_codec(None, mapping))
    assert recorded.record.reply_contract == "event"
    _assert_nobody_there(*recorded.judge())


def _event_record(*, events=(), beats=True):
    rec = record([45.0] * 200, setpoint=45.0, deadband=5.0, events=events,
                 heartbeat_every=10 if beats else 10**9)
    if not beats:
        rec.heartbeat_t_s = np.empty(0)
    rec.reply_contract = "event"
    return rec


@pytest.mark.parametrize("events, beats, failed", [
    ((), False, True),                       # nothing from a controller: nobody there
    (((0.5, False, False),), False, False),  # one ValveCmd: a controller holding its valves
    ((), True, False),                       # its heartbeats show it
])
def test_the_rule_on_hand_made_records(events, beats, failed):
    failures = {m.name: m for m in evaluate(_event_record(events=events, beats=beats))}[
        "controller.failures"]
    assert failures.passed is not failed


def test_other_contracts_and_an_old_report_are_not_counted_twice():
    rec = _event_record(beats=False)
    rec.reply_contract = "echo"  # the missed replies say it there
    assert {m.name: m for m in evaluate(rec)}["controller.failures"].passed
    rec.reply_contract = "event"
    rec.controller_failures = [(20.0, NO_CONTROLLER)]  # as a loop before this recorded it
    assert {m.name: m for m in evaluate(rec)}["controller.failures"].value == 1


def test_the_failure_says_how_long_the_run_was_not_the_whole_run():
    # A run cut short (aborted) is not the whole run its scenario asked for.
    rec = _event_record(beats=False)
    rec.duration_s = 7.3
    failures = {m.name: m for m in evaluate(rec)}["controller.failures"]
    assert "in the run's 7.3 s" in failures.detail and "whole run" not in failures.detail


def test_the_html_report_shows_the_failure_from_the_checks(nobody, tmp_path):
    from hil.report.html import write_run_report

    _, folder, _ = nobody
    page = write_run_report(folder, tmp_path / "report.html").read_text(encoding="utf-8")
    # report.json's own list is the loop's, which no longer holds it: the checks do.
    section = page[page.index("<h2>controller failures</h2>"):page.index("<h2>checks</h2>")]
    assert "nothing shows a controller on the bus" in section


def _copy_with_report(folder, dst, change):
    import json
    import shutil

    shutil.copytree(folder, dst)
    report = json.loads((dst / "report.json").read_text())
    change(report)
    (dst / "report.json").write_text(json.dumps(report))
    return dst


def test_the_contract_is_the_one_the_run_recorded_not_the_mapping_file_now(nobody, tmp_path):
    _, folder, mapping = nobody
    # The mapping file edited after the run: the run spoke the event contract all the same.
    edited = tmp_path / "edited.toml"
    edited.write_text(mapping.read_text().replace('reply = "event"', 'reply = "echo"'))

    def point_at_edited(report):
        assert report["protocol"]["reply_contract"] == "event"
        report["protocol"]["mapping"] = str(edited)

    copy = _copy_with_report(folder, tmp_path / "run", point_at_edited)
    recorded = load(copy)
    assert recorded.record.reply_contract == "event"
    _assert_nobody_there(*recorded.judge())


def test_a_recorded_contract_that_is_none_is_refused_naming_the_field(nobody, tmp_path):
    from hil.errors import ConfigError

    _, folder, _ = nobody

    def spoil(report):
        report["protocol"]["reply_contract"] = "maybe"

    copy = _copy_with_report(folder, tmp_path / "run", spoil)
    with pytest.raises(ConfigError) as error:
        load(copy)
    assert error.value.field == "protocol.reply_contract" and "maybe" in error.value.message
