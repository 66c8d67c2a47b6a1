"""The "smaller defects found by a first-time user" of issue 10, each as that user met it."""

from __future__ import annotations

import importlib.util
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import can
import pytest

from hil.bus.open import _explain
from hil.errors import ControllerError
from hil.runner.controller import StubProcess, StubSettings
from hil.runner.run import RunOptions, run_bench
from tests.inputs.conftest import assert_refused, hil, hil_process


def hil_out(capsys, *argv) -> tuple[int, str, str]:
    """``hil ARGV`` in this process: (exit code, stdout, stderr)."""
    from hil.cli import main

    capsys.readouterr()
    try:
        code = main([str(a) for a in argv])
    except SystemExit as stop:
        code = stop.code
    captured = capsys.readouterr()
    return int(code), captured.out, captured.err


def _missing_socketcan() -> str:
    """A SocketCAN channel that cannot open here: vcan0 where the kernel has no CAN (this
    machine), else a name no interface has."""
    try:
        can.Bus(interface="socketcan", channel="vcan0").shutdown()
    except OSError:
        return "vcan0"
    return "hilnone0"


def test_a_failed_socketcan_run_leaves_no_folder_and_check_says_so(capsys, tmp_path,
                                                                   monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, err = hil(capsys, "run", "--bus", f"socketcan:{_missing_socketcan()}",
                    "--out", "runs/sc", "--no-dashboard")
    assert code == 3 and "Traceback" not in err
    assert not Path("runs").exists()  # no half-written folder
    for command in ("check", "report"):
        code, err = hil(capsys, command, "runs/sc")
        assert_refused(code, err, "runs/sc")


@pytest.mark.parametrize("suffix", [".blf", ".asc", ".log", ".csv", ".trc"])
def test_check_of_an_empty_watch_log_is_one_line(capsys, tmp_path, suffix):
    log = tmp_path / f"watch{suffix}"
    code, _err = hil(capsys, "watch", "--bus", f"virtual:empty-{tmp_path.name}",
                     "--duration", "0.3", "--no-dashboard", "--log", log)
    assert code == 2 and log.exists()  # nothing to judge: inconclusive, and a log written
    code, err = hil(capsys, "check", log)
    assert_refused(code, err, str(log), "no CAN frame")


def test_bus_log_offers_only_what_python_can_reads_back(capsys, tmp_path):
    for name, says in (("bus.txt", "cannot read it back"), ("bus.mf4", "in memory")):
        code, err = hil(capsys, "run", "--no-dashboard", "--bus-log", name, "--out",
                        tmp_path / "x")
        assert_refused(code, err, "--bus-log", name)
        assert says in err
    assert not (tmp_path / "x").exists()
    _code, text, _err = hil_out(capsys, "run", "--help")
    assert ".mf4" not in text and ".txt" not in text and ".blf" in text


@pytest.mark.mf4
def test_an_mf4_log_is_read_with_the_mf4_extra(capsys, tmp_path, good_run):
    pytest.importorskip("asammdf", reason="the mf4 extra: make test runs this in .venv-mf4")
    mf4 = tmp_path / "bus.mf4"
    with can.LogReader(str(good_run / "bus.blf")) as reader, can.Logger(str(mf4)) as writer:
        for msg in reader:
            writer(msg)
    code, from_blf, _err = hil_out(capsys, "check", good_run / "bus.blf")
    code_mf4, from_mf4, err = hil_out(capsys, "check", mf4)
    assert (code_mf4, err) == (code, "")
    def outcomes(text):  # check -> outcome (MF4 keeps timestamps to about a microsecond)
        rows = [line.split("│") for line in text.splitlines() if line.startswith("│")]
        return {cells[1].strip(): cells[4].strip() for cells in rows}

    assert outcomes(from_mf4) == outcomes(from_blf) and len(outcomes(from_blf)) > 20
    assert from_mf4.splitlines()[-1] == from_blf.splitlines()[-1]  # the verdict
    empty = tmp_path / "empty.mf4"
    empty.write_bytes(b"")
    code, err = hil(capsys, "check", empty)
    assert_refused(code, err, str(empty))


def test_an_mf4_log_without_the_extra_names_the_extra(capsys, tmp_path):
    if importlib.util.find_spec("asammdf") is not None:
        pytest.skip("asammdf is installed here: the mf4 pass runs the reading test instead")
    log = tmp_path / "bus.mf4"
    log.write_bytes(b"MDF     4.10    ")  # what is in it is never reached without asammdf
    for command in ("check", "replay"):
        code, err = hil(capsys, command, log, *(["--bus", "virtual:mf4"] if command == "replay"
                                                else []))
        assert_refused(code, err, str(log))
        assert "pip install 'vbs-hil[mf4]'" in err and "python-can with" not in err


def test_the_matplotlib_hint_keeps_its_extra(tmp_path, monkeypatch):
    from rich.console import Console

    from hil.report import report_after_run

    run_bench(RunOptions(duration_s=1, out_dir=tmp_path / "r"))
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # as if it were not installed
    console = Console(record=True, width=200)
    assert report_after_run(tmp_path / "r", console) is None
    assert "pip install 'vbs-hil[plot]'" in console.export_text()


def test_progress_lines_in_a_pipe_stay_one_line_each(tmp_path):
    # Progress is printed every 0.2 s of wall clock: a run long enough to take some (the paper
    # run's 315 s take a fifth of a second now, 900 s of long-mission half a second or more).
    result = hil_process("run", "--no-dashboard", "--scenario", "long-mission", "--duration",
                         "900", "--html", "off", "--out", tmp_path / "r", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    progress = [line for line in lines if line.startswith("t=")]
    assert progress
    assert all("missed" in line for line in progress), result.stdout  # nothing wrapped
    assert any(len(line) > 80 for line in progress)
    assert not any(line.startswith(" ") and "opens" in line for line in lines)


@pytest.mark.wallclock
@pytest.mark.skipif(shutil.which("setpriv") is None or os.geteuid() != 0,
                    reason="needs setpriv and root to drop CAP_SYS_NICE")
def test_a_refused_sched_fifo_is_said_at_the_start_and_in_the_report(tmp_path):
    command = ["setpriv", "--inh-caps", "-sys_nice", "--bounding-set", "-sys_nice",
               sys.executable, "-m", "hil", "run", "--realtime", "--duration", "1.5",
               "--no-dashboard", "--out", str(tmp_path / "r")]
    result = subprocess.run(command, capture_output=True, text=True, timeout=120,
                            stdin=subprocess.DEVNULL, cwd=tmp_path)
    lines = result.stdout.splitlines()
    said = next(i for i, line in enumerate(lines) if "SCHED_FIFO refused" in line)
    assert said < next(i for i, line in enumerate(lines) if "checks" in line)  # at the start
    assert "setcap cap_sys_nice" in result.stdout and "real-board.md" in result.stdout
    report = (tmp_path / "r" / "report.json").read_text()
    assert "SCHED_FIFO refused" in report
    if (tmp_path / "r" / "report.html").exists():
        html = (tmp_path / "r" / "report.html").read_text()
        assert "SCHED_FIFO refused" in html and "LimitRTPRIO" in html


def test_the_stub_start_up_timeout_is_an_option_the_message_names():
    process = StubProcess("virtual:never", StubSettings("kf", 5.0))
    with pytest.raises(ControllerError) as info:
        process.start(timeout_s=0.01)
    assert "--stub-timeout" in str(info.value) and "stub_start_timeout_s" in str(info.value)
    assert RunOptions().stub_start_timeout_s >= 40  # the slow guest needed 21.8 s
    code = subprocess.run([sys.executable, "-m", "hil", "run", "--help"], capture_output=True,
                          text=True, timeout=60).stdout
    assert "--stub-timeout" in code


def test_socketcan_on_a_kernel_without_can_points_where_help_is():
    text = str(_explain("socketcan:vcan0", "socketcan", "vcan0",
                        OSError(97, "Address family not supported by protocol")))
    assert "modprobe" in text and "sudo modprobe vcan" not in text  # says why it cannot help
    for where in ("make test-vcan", "slcan-pty", "udp_multicast:", "network namespace"):
        assert where in text


def test_a_fast_runs_log_does_not_judge_the_modelled_latency(capsys, tmp_path):
    run = run_bench(RunOptions(duration_s=20, out_dir=tmp_path / "fast"))
    own = run.check("timing.response_latency_p99_ms").value
    assert own < 10.0  # the stub's own answer, in wall time
    code, out, _err = hil_out(capsys, "check", tmp_path / "fast" / "bus.blf")
    assert code == 0
    row = next(line for line in out.splitlines() if "response_latency_p99_ms" in line)
    assert "not judged" in row and "10 ms" not in row
    assert "modelled latency" in out
    # Figures for people: no exponent anywhere in the table.
    assert not re.search(r"\d\.\d+e[-+]\d", out), out


@pytest.mark.wallclock
def test_a_real_time_runs_log_judges_its_latency(capsys, tmp_path):
    run_bench(RunOptions(duration_s=2, out_dir=tmp_path / "rt", fast=False))
    _code, out, _err = hil_out(capsys, "check", tmp_path / "rt" / "bus.blf")
    row = next(line for line in out.splitlines() if "response_latency_p99_ms" in line)
    assert "not judged" not in row and " ms" in row
