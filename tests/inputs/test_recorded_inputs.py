"""Recorded data given to hil check, hil replay and hil report: corrupt, truncated, unsorted,
type-confused or empty files are a one-line error naming the file (exit 3)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.inputs.conftest import assert_refused, hil


def _lines(path: Path, change) -> None:
    lines = path.read_text().splitlines()
    path.write_text("\n".join(change(lines)) + "\n")


def _t(line: str, t: str) -> str:
    return ",".join([t, *line.split(",")[1:]])


def _report(folder: Path, change) -> None:
    report = json.loads((folder / "report.json").read_text())
    change(report)
    (folder / "report.json").write_text(json.dumps(report))


BREAK = {
    "trace truncated": ("trace.csv", "line", lambda f: (f / "trace.csv").write_bytes(
        (f / "trace.csv").read_bytes()[:-25])),
    "trace unsorted": ("trace.csv", "increasing sample times", lambda f: _lines(
        f / "trace.csv", lambda ls: [ls[0], ls[2], ls[1], *ls[3:]])),
    "trace duplicate time": ("trace.csv", "without duplicates", lambda f: _lines(
        f / "trace.csv", lambda ls: [ls[0], ls[1], _t(ls[2], ls[1].split(",")[0]), *ls[3:]])),
    "trace NaN time": ("trace.csv", "expected a finite number", lambda f: _lines(
        f / "trace.csv", lambda ls: [ls[0], _t(ls[1], "nan"), *ls[2:]])),
    "trace valve 2": ("trace.csv", "expected 0 or 1", lambda f: _lines(
        f / "trace.csv",
        lambda ls: [ls[0], ",".join([*ls[1].split(",")[:6], "2", *ls[1].split(",")[7:]]),
                    *ls[2:]])),
    "trace header only": ("trace.csv", "no sample", lambda f: _lines(
        f / "trace.csv", lambda ls: ls[:1])),
    "report truncated": ("report.json", "not valid JSON", lambda f: (f / "report.json")
                         .write_text((f / "report.json").read_text()[:100])),
    "aborted as a string": ("aborted", "expected true or false", lambda f: _report(
        f, lambda r: r.update(aborted="false"))),
    "period as a string": ("record.sample_period_s", "expected a number", lambda f: _report(
        f, lambda r: r["record"].update(sample_period_s="0.1"))),
    "rejected count as a string": ("bus.rejected.crc", "whole number", lambda f: _report(
        f, lambda r: r["bus"].update(rejected={"crc": "3"}))),
    "bus log named by a path": ("bus.log", "inside the run folder", lambda f: _report(
        f, lambda r: r["bus"].update(log="../other/bus.blf"))),
    "report NaN": ("report.json", "NaN is not JSON", lambda f: (f / "report.json").write_text(
        (f / "report.json").read_text().replace('"samples": ', '"x": NaN, "samples": ', 1))),
    "blf truncated": ("bus.blf", "truncated", lambda f: (f / "bus.blf").write_bytes(
        (f / "bus.blf").read_bytes()[:300])),
    "blf garbage": ("bus.blf", "cannot read", lambda f: (f / "bus.blf").write_bytes(
        b"LOGG" + b"\0" * 60)),
    "blf empty": ("bus.blf", "cannot read", lambda f: (f / "bus.blf").write_bytes(b"")),
}


_FILES = ("trace.csv", "bus.blf")


def _break(folder: Path, how: str) -> tuple[str, str]:
    """Break ``folder`` as ``how`` says. A broken trace or bus log is caught first by the
    digests report.json keeps (tested below); drop them, as a folder from before digests has
    none, so that the readers' own checks are what is tested here."""
    culprit, message, edit = BREAK[how]
    edit(folder)
    if culprit in _FILES:
        _report(folder, lambda r: r.pop("files", None))
    return culprit, message


@pytest.mark.parametrize("how", list(BREAK))
def test_hil_check_refuses_a_broken_run_folder(capsys, run_copy, how):
    culprit, message = _break(run_copy, how)
    code, err = hil(capsys, "check", run_copy)
    assert_refused(code, err, culprit, message)


@pytest.mark.parametrize("how", [h for h, (culprit, _, _) in BREAK.items() if culprit in _FILES])
def test_a_broken_file_does_not_match_its_digest(capsys, run_copy, how):
    culprit, _, edit = BREAK[how]
    edit(run_copy)
    code, err = hil(capsys, "check", run_copy)
    assert_refused(code, err, culprit, "not the file this run wrote")


@pytest.mark.parametrize("how", ["trace NaN time", "aborted as a string", "blf truncated"])
def test_hil_report_refuses_a_broken_run_folder(capsys, run_copy, how):
    pytest.importorskip("matplotlib")
    culprit, message = _break(run_copy, how)
    code, err = hil(capsys, "report", run_copy)
    assert_refused(code, err, culprit, message)
    assert not (run_copy / "report.html").exists()


LOGS = {
    "empty candump log": ("", "holds no CAN frame"),
    "going back in time": ("(5.0) vcan0 100#0000000000000000\n"
                           "(1.0) vcan0 100#0000000000000000\n", "time order"),
    "NaN time": ("(nan) vcan0 100#0000000000000000\n", "finite time"),
    "garbage line": ("(1.0) vcan0 zz#zz\n", "cannot read"),
    "foreign frames only": ("(1.0) vcan0 123#00\n(2.0) vcan0 124#00\n", "nothing to judge"),
}


@pytest.mark.parametrize("how", list(LOGS))
def test_hil_check_refuses_a_broken_bus_log(capsys, tmp_path, how):
    text, message = LOGS[how]
    log = tmp_path / "bus.log"
    log.write_text(text)
    code, err = hil(capsys, "check", log)
    assert_refused(code, err, str(log), message)


@pytest.mark.parametrize("how", ["empty candump log", "going back in time", "NaN time",
                                 "garbage line"])
def test_hil_replay_refuses_an_unreadable_log_before_the_bus(capsys, tmp_path, how):
    """Today's main replays "0 frames" and exits 0."""
    text, message = LOGS[how]
    log = tmp_path / "bus.log"
    log.write_text(text)
    code, err = hil(capsys, "replay", log, "--bus", "virtual:bad-input", "--fast")
    assert_refused(code, err, str(log), message)


def test_hil_replay_refuses_a_truncated_blf(capsys, run_copy):
    BREAK["blf truncated"][2](run_copy)
    code, err = hil(capsys, "replay", run_copy / "bus.blf", "--bus", "virtual:bad-input",
                    "--fast")
    assert_refused(code, err, "bus.blf", "truncated")


def test_a_good_run_still_checks_and_replays(capsys, good_run):
    code, err = hil(capsys, "check", good_run)
    assert code == 0, err
    code, err = hil(capsys, "replay", good_run / "bus.blf", "--bus", "virtual:bad-input",
                    "--fast")
    assert code == 0, err


def test_hil_report_refuses_a_type_confused_sweep_json(capsys, tmp_path):
    pytest.importorskip("matplotlib")
    sweep = tmp_path / "sweep.json"
    sweep.write_text(json.dumps({"rows": "no"}))
    code, err = hil(capsys, "report", sweep)
    assert_refused(code, err, str(sweep), "sweep")
