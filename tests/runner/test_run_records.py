"""Records that survive and verdicts that can be trusted (issue 13; docs/reliability.md).

A run folder never shows an earlier run's verdict, a run that did not finish is judged
``incomplete`` (exit 4), files that are not the run's own are refused, SIGTERM and SIGHUP stop a
run like Ctrl-C, a SIGKILL loses at most about a second of the trace and the bus log, and the
stub process never outlives its bench.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest
from helpers.procs import alive, children

from hil.checks import Verdict
from hil.cli import main
from hil.recorded import load
from hil.runner.recorder import Recorder
from hil.runner.run import RunOptions, run_bench
from hil.trace import TraceRow
from tests.judged import QUICK_STEP

HIL = [sys.executable, "-m", "hil"]
LOADCELL_ID = 0x100


def hil_here(capsys, *argv: str) -> tuple[int, str, str]:
    """``hil ARGV`` in this process (no interpreter start-up): exit code, stdout, stderr."""
    capsys.readouterr()
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def start_realtime(out: Path, *extra: str, prefix: tuple[str, ...] = ()) -> subprocess.Popen:
    return subprocess.Popen(
        [*prefix, *HIL, "run", "--realtime", "--no-dashboard", "--out", str(out), *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def wait_for_samples(out: Path, process: subprocess.Popen, until_s: float) -> None:
    """Until this run's trace on disk reaches run time ``until_s`` (it is flushed twice a
    second); an earlier run's trace in the folder does not count."""
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        assert process.poll() is None, process.communicate()
        try:
            started = json.loads((out / "report.json").read_text()).get("pid") == process.pid
        except (OSError, ValueError):
            started = False
        if not started:
            time.sleep(0.05)
            continue
        with (out / "trace.csv").open() as handle:
            rows = handle.read().splitlines()[1:]
        if rows and float(rows[-1].split(",")[0]) >= until_s:
            return
        time.sleep(0.05)
    raise AssertionError(f"the run never reached {until_s} s")


# -- run folders and verdicts -----------------------------------------------------------------


@pytest.mark.wallclock
def test_a_killed_run_leaves_no_earlier_verdict_and_loses_under_a_second(tmp_path, capsys):
    out = tmp_path / "X"
    assert run_bench(RunOptions(scenario=str(QUICK_STEP), out_dir=out)).verdict is Verdict.PASS
    from hil.report import have_matplotlib, report_after_run

    report_after_run(out)
    assert (out / "report.html").exists() == have_matplotlib()
    assert json.loads((out / "report.json").read_text())["verdict"] == "pass"
    process = start_realtime(out)
    try:
        wait_for_samples(out, process, 3.0)
        time.sleep(0.8)  # kill at no particular moment between two flushes
    finally:
        process.kill()
        kill_unix = time.time()
        process.communicate()
    report = json.loads((out / "report.json").read_text())
    assert report["verdict"] == "incomplete"
    assert not (out / "report.html").exists()
    # Run time 0 comes after the report was started, so this over-states what was lost.
    run_time_at_kill = kill_unix - report["started_unix_s"]
    rows = list(csv.DictReader((out / "trace.csv").open()))
    assert run_time_at_kill - float(rows[-1]["t_s"]) < 1.0
    frames = list(can.LogReader(str(out / "bus.blf")))
    loadcells = [m for m in frames if m.arbitration_id == LOADCELL_ID]
    assert run_time_at_kill - loadcells[-1].timestamp < 1.0
    assert len(loadcells) >= len(rows)

    code, stdout, stderr = hil_here(capsys, "check", str(out))
    assert code == 4, stdout + stderr
    assert "verdict: incomplete" in stdout and "did not finish" in stdout
    pytest.importorskip("matplotlib")
    code, stdout, stderr = hil_here(capsys, "report", str(out))
    assert code == 4, stdout + stderr
    assert "verdict: incomplete" in stdout
    assert 'class="verdict incomplete"' in (out / "report.html").read_text()


def test_the_marker_says_incomplete_until_the_run_is_judged(tmp_path):
    recorder = Recorder(tmp_path, started={"scenario": {"duration_s": 10.0}})
    assert json.loads((tmp_path / "report.json").read_text())["verdict"] == "incomplete"
    recorder.close()
    run = load(tmp_path)
    assert run.incomplete
    assert run.judge()[1] is Verdict.INCOMPLETE


def test_a_recording_shorter_than_its_scenario_is_incomplete_not_a_pass(tmp_path, capsys):
    out = tmp_path / "run"
    assert run_bench(RunOptions(scenario=str(QUICK_STEP), out_dir=out)).verdict is Verdict.PASS
    report = json.loads((out / "report.json").read_text())
    report.pop("files", None)  # a report from before digests: only the length can tell
    (out / "report.json").write_text(json.dumps(report))
    lines = (out / "trace.csv").read_text().splitlines(keepends=True)
    (out / "trace.csv").write_text("".join(lines[: len(lines) // 2]))
    code, stdout, stderr = hil_here(capsys, "check", str(out))
    assert code == 4, stdout + stderr
    assert "verdict: incomplete" in stdout and "cut short" in stdout
    pytest.importorskip("matplotlib")
    # hil report judges now: the stored "pass" is not what it prints.
    code, stdout, stderr = hil_here(capsys, "report", str(out))
    assert code == 4, stdout + stderr
    assert "verdict: incomplete" in stdout


def test_another_runs_bus_log_is_refused_naming_the_file(tmp_path, capsys):
    a, b = tmp_path / "a", tmp_path / "b"
    run_bench(RunOptions(duration_s=30, seed=1, out_dir=a))
    run_bench(RunOptions(duration_s=30, seed=2, out_dir=b))
    digests = json.loads((a / "report.json").read_text())["files"]
    assert set(digests) == {"trace.csv", "bus.blf"}
    assert len(digests["bus.blf"]["sha256"]) == 64
    shutil.copy(b / "bus.blf", a / "bus.blf")
    code, stdout, stderr = hil_here(capsys, "check", str(a))
    assert code == 3, stdout + stderr
    assert "bus.blf" in stderr and "not the file this run wrote" in stderr


def test_default_folders_are_unique_within_one_second(tmp_path, monkeypatch):
    from hil.cli import run as run_cli

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(run_cli.time, "strftime", lambda _fmt: "20261214-120000")
    args = argparse.Namespace(scenario="paper-step", controller="kf")
    folders = {run_cli._default_out(args)[0] for _ in range(3)}
    assert len(folders) == 3 and all(f.is_dir() for f in folders)


def test_two_runs_started_together_get_folders_of_their_own(tmp_path):
    argv = [*HIL, "run", "--scenario", str(QUICK_STEP), "--no-dashboard"]
    runs = [subprocess.Popen(argv, cwd=tmp_path, stdout=subprocess.DEVNULL)
            for _ in range(2)]
    for process in runs:
        assert process.wait(timeout=120) == 0
    folders = sorted((tmp_path / "runs").iterdir())
    assert len(folders) == 2
    for folder in folders:
        assert load(folder).judge()[1] is Verdict.PASS  # each its own files, digests verified


# -- signals and crashes ----------------------------------------------------------------------


@pytest.mark.wallclock
@pytest.mark.parametrize("sig, code", [(signal.SIGTERM, 143), (signal.SIGHUP, 129)])
def test_sigterm_and_sighup_stop_a_run_like_ctrl_c(tmp_path, sig, code):
    out = tmp_path / "run"
    process = start_realtime(out)
    try:
        wait_for_samples(out, process, 1.0)
        process.send_signal(sig)
        stdout, stderr = process.communicate(timeout=30)
    finally:
        process.kill()
    assert process.returncode == code, stdout + stderr
    assert f"stopped by {signal.Signals(sig).name}" in stdout
    report = json.loads((out / "report.json").read_text())
    assert report["verdict"] == "aborted" and report["aborted"] is True
    rows = (out / "trace.csv").read_text().splitlines()[1:]
    assert report["samples"] == len(rows) >= 10
    assert load(out).judge()[1] is Verdict.ABORTED


def test_the_recorder_hands_samples_and_frames_to_the_os_on_its_interval(tmp_path):
    recorder = Recorder(tmp_path, flush_interval_s=0.0)
    frame = can.Message(timestamp=0.0, arbitration_id=LOADCELL_ID, data=bytes(8),
                        is_extended_id=False)
    recorder.on_frame(frame)
    recorder.on_sample(TraceRow(0.0, *(1.0,) * 13))
    # Read while the recorder is still open, as after a SIGKILL.
    assert len((tmp_path / "trace.csv").read_text().splitlines()) == 2
    assert [m.arbitration_id for m in can.LogReader(str(tmp_path / "bus.blf"))] == [LOADCELL_ID]
    recorder.close()


def _stub_dies_with_bench(out: Path, spec: str, prefix: tuple[str, ...] = ()) -> None:
    process = start_realtime(out, "--bus", spec, prefix=prefix)
    stubs: list[int] = []
    try:
        wait_for_samples(out, process, 1.0)
        stubs += [pid for pid in children(process.pid)
                  if b"firmware_stub" in Path(f"/proc/{pid}/cmdline").read_bytes()]
        assert len(stubs) == 1
        process.kill()
        process.communicate()
        deadline = time.monotonic() + 1.0
        while alive(stubs[0]) and time.monotonic() < deadline:
            time.sleep(0.01)
        assert not alive(stubs[0]), "the stub outlived its bench"
    finally:
        process.kill()
        for pid in stubs:  # an orphan (the bug this tests) must not outlive the test either
            if alive(pid):
                os.kill(pid, signal.SIGKILL)


@pytest.mark.wallclock
def test_the_stub_dies_with_a_sigkilled_bench_on_slcan_pty(tmp_path):
    _stub_dies_with_bench(tmp_path / "run", "slcan-pty")


@pytest.mark.netns
def test_the_stub_dies_with_a_sigkilled_bench_on_udp_multicast(tmp_path, netns):
    _stub_dies_with_bench(tmp_path / "run", "udp_multicast:239.74.163.2",
                          prefix=("ip", "netns", "exec", netns))


def test_a_stub_whose_parent_is_gone_does_not_start():
    done = subprocess.run(
        [sys.executable, "-m", "firmware_stub", "--bus", "virtual:orphan", "--parent", "1"],
        capture_output=True, text=True, timeout=60, stdin=subprocess.PIPE)
    assert done.returncode == 1
    assert "parent process 1 is gone" in done.stderr


def test_run_bench_writes_digests_that_match(tmp_path):
    result = run_bench(RunOptions(duration_s=5, out_dir=tmp_path))
    files = result.report["files"]
    assert files["trace.csv"]["bytes"] == (tmp_path / "trace.csv").stat().st_size
    assert load(tmp_path).judge()[1] is result.verdict


def test_an_earlier_runs_bus_log_of_another_name_goes_and_nothing_else(tmp_path):
    run_bench(RunOptions(duration_s=5, out_dir=tmp_path, bus_log="bus.asc"))
    (tmp_path / "notes.txt").write_text("the user's own")
    run_bench(RunOptions(duration_s=5, out_dir=tmp_path))
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "bus.blf", "notes.txt", "report.json", "trace.csv"]
    assert load(tmp_path).bus_log.name == "bus.blf"
