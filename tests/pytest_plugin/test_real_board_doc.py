"""``docs/real-board.md``'s first session, as written, against the firmware stub posing as the
board behind an slcan pseudo-terminal (python-can's real slcan driver, as with a CANable):
an empty folder, the page's ``vbs-hil.toml``, ``conftest.py`` and test, then
``hil config`` and ``pytest --hil-bus slcan:/dev/pts/N --hil-controller external
--hil-realtime``."""

from __future__ import annotations

import os
import re
import select
import shlex
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hil.checks import BENCH_SELF_CHECKS
from tests.judged import QUICK_STEP

DOC = Path(__file__).resolve().parents[2] / "docs" / "real-board.md"
BIN = Path(sys.executable).parent


def blocks(first_line: str) -> str:
    """The fenced block of the page whose first line is ``first_line``."""
    for block in re.findall(r"```(?:python|toml)\n(.*?)```", DOC.read_text(), re.S):
        if block.startswith(first_line):
            return block
    raise AssertionError(f"docs/real-board.md has no block starting {first_line!r}")


@pytest.fixture
def board(tmp_path):
    """``firmware-stub --slcan-pty``: the board, reached through an slcan device."""
    pytest.importorskip("serial")
    command = [str(BIN / "firmware-stub"), "--slcan-pty", "--controller", "kf"]
    stub = subprocess.Popen(command,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            stdin=subprocess.DEVNULL)
    device, buffer, end = None, b"", time.monotonic() + 60
    try:
        while device is None and time.monotonic() < end:
            ready, _, _ = select.select([stub.stdout], [], [], 1.0)
            if ready:
                buffer += os.read(stub.stdout.fileno(), 4096)
                found = re.search(rb"slcan device: (\S+)", buffer)
                device = found.group(1).decode() if found else None
        assert device, buffer
        yield device
    finally:
        stub.terminate()
        stub.wait(10)


#: The page's test runs 30 s and 70 s of real time. The real-time session below runs the same
#: test with shorter runs (the second, whose run must be judged, on tests/quick-step.toml, whose
#: step comes 0.5 s in, where paper-step's first step is at 52.5 s): what it proves (the bench
#: config's clock and controller, the reset hook before each run, every run's files, a
#: real-time pass over slcan) does not need the length, and the page's test as written, 30 s
#: and 70 s, passes in lock-step in
#: test_the_first_session_passes_in_simulated_time.
#: The page's runs, shortened for the wall clock's sake; the second too short to judge the
#: controller (record.longest_judged_hold_s) with the default bound, so it is lowered with it,
#: on purpose: the session's mechanics are what is tested, and the page's own runs are long
#: enough.
REAL_TIME_DURATIONS = {
    "duration_s=30": "duration_s=6",
    'hil_run("paper-step", deadband_lbf=5.0, duration_s=70)':
        f'hil_run({str(QUICK_STEP)!r}, deadband_lbf=5.0, duration_s=10, '
        'limits={"record.longest_judged_hold_s": 8.0})',
}


def shortened(test: str) -> str:
    """The page's test with :data:`REAL_TIME_DURATIONS`; fails if the page no longer has them."""
    for written, short in REAL_TIME_DURATIONS.items():
        assert test.count(written) == 1, f"docs/real-board.md's test has no single {written}"
        test = test.replace(written, short)
    return test


def _session(folder: Path, board: str, *clock: str,
             test: str | None = None) -> tuple[subprocess.CompletedProcess, Path]:
    """The page's files in ``folder`` (empty; ``test`` instead of the page's test file when
    given), ``hil config``, then the page's pytest command with ``clock`` added; returns
    pytest's result and the reset hook's log."""
    folder.mkdir()
    (folder / "vbs-hil.toml").write_text(blocks("# vbs-hil.toml"))
    (folder / "conftest.py").write_text(blocks("# conftest.py"))
    (folder / "test_board.py").write_text(test or blocks("# test_board.py"))
    resets = folder / "resets.log"
    env = {k: v for k, v in os.environ.items() if not k.startswith(("CAN_", "VBS_"))}
    env["VBS_BOARD_RESET"] = shlex.join(
        [sys.executable, "-c", f"open({str(resets)!r}, 'a').write('reset\\n')"])
    env["VBS_BOARD_BOOT_S"] = "0.2"
    shown = subprocess.run([str(BIN / "hil"), "config"], cwd=folder, env=env,
                           capture_output=True, text=True, timeout=60)
    assert re.search(r"controller\s+external\s+vbs-hil.toml:controller", shown.stdout), shown
    assert re.search(r"clock\s+realtime\s+vbs-hil.toml:clock", shown.stdout), shown
    result = subprocess.run(
        [str(BIN / "pytest"), "--hil-bus", f"slcan:{board}", "--hil-controller", "external",
         "--hil-realtime", *clock, "-p", "no:randomly", "-p", "no:cacheprovider", "-q",
         "--hil-out", "runs"],
        cwd=folder, env=env, capture_output=True, text=True, timeout=400)
    return result, resets


# wallclock: a fast run whose controller is a process needs a pass, and the reply latency it is
# judged on is the host's (hil.study.engine.WALL_CLOCK_CHECKS) even on the simulated clock.
@pytest.mark.wallclock
def test_the_first_session_passes_in_simulated_time(board, tmp_path):
    """The page's files with the bench config's clock set to lock-step: the same board, the
    same hook and test, judged on the simulated clock but for the reply latency (a process
    answers), which a loaded machine may fail alone: then it is not judged.
    (``--hil-fast`` beside the page's ``--hil-realtime`` is refused: one clock.)"""
    result, _resets = _session(tmp_path / "both", board, "--hil-fast")
    assert result.returncode == pytest.ExitCode.USAGE_ERROR  # --hil-fast and --hil-realtime
    folder = tmp_path / "vbs-bench"
    folder.mkdir()
    (folder / "vbs-hil.toml").write_text(
        blocks("# vbs-hil.toml").replace('clock = "realtime"', 'clock = "fast"'))
    (folder / "conftest.py").write_text(blocks("# conftest.py"))
    (folder / "test_board.py").write_text(blocks("# test_board.py"))
    result = subprocess.run(
        [str(BIN / "pytest"), "--hil-bus", f"slcan:{board}", "-p", "no:randomly", "-p",
         "no:cacheprovider", "-q"], cwd=folder, capture_output=True, text=True, timeout=400,
        env={k: v for k, v in os.environ.items() if not k.startswith(("CAN_", "VBS_"))})
    if result.returncode == 1:
        # The page's test asserts the reply latency, wall clock even in lock-step (a process
        # answers): on a loaded machine only that may fail, and is then not judged.
        _skip_if_only_timing_failed_under_load(result.stdout, "the reply latency")
    assert result.returncode == 0, result.stdout + result.stderr
    assert "2 passed" in result.stdout


@pytest.mark.wallclock
def test_the_first_session_of_docs_real_board(board, tmp_path):
    """As written, with shorter runs (:data:`REAL_TIME_DURATIONS`): real time against the board.
    The session's mechanics (the config read, the hook run before each run, every file kept)
    always; the pass needs a machine that is not overloaded, since the wall clock is what is
    judged."""
    folder = tmp_path / "vbs-bench"
    result, resets = _session(folder, board, test=shortened(blocks("# test_board.py")))
    output = result.stdout + result.stderr
    assert result.returncode in (0, 1), output  # ran: no usage or internal error
    assert re.search(r"\b2 (passed|failed)|1 passed, 1 failed|1 failed, 1 passed", output), output
    assert resets.read_text().count("reset") == 2  # the hook ran before each run
    reports = sorted((folder / "runs").rglob("report.json"))
    assert len(reports) == 2
    if result.returncode == 0:
        return
    _skip_if_only_timing_failed_under_load(output, "real time")
    raise AssertionError(output)


def _skip_if_only_timing_failed_under_load(output: str, what: str) -> None:
    """Skip (not judged) a session whose only failed checks are timing ones, on a machine whose
    load is above its cores: the wall clock it was judged on was the other sessions'. Or, at
    any load, one whose only failed checks are the bench's own (its schedule, a gap in its
    LoadCells, replies missed while it was late): the run itself said it could not judge the
    board (inconclusive), as the product does; a failure of the board's still fails."""
    failed = set(re.findall(r"^\s+(\w+\.\w+) = .*: FAIL", output, re.M))
    if failed and failed <= BENCH_SELF_CHECKS:
        pytest.skip(f"{what}: the bench was late on this host ({', '.join(sorted(failed))}), "
                    "so the run was inconclusive; rerun it alone")
    load, cores = os.getloadavg()[0], os.cpu_count() or 1
    if failed and all(name.startswith("timing.") for name in failed) and load > cores:
        pytest.skip(f"{what} judged on a machine with load {load:.1f} on {cores} cores: "
                    f"only timing checks failed ({', '.join(sorted(failed))}); rerun it alone")
