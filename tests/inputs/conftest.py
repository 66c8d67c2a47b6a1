"""Shared by the bad-input tests: the ``hil`` command line in this process, a real run folder."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from hil.cli import main
from hil.runner.run import RunOptions, run_bench
from tests.judged import QUICK_STEP


def hil(capsys, *argv: str) -> tuple[int, str]:
    """``hil ARGV`` through :func:`hil.cli.main`: (exit code, stderr). A traceback would fail
    the test by itself (the exception propagates)."""
    try:
        code = main([str(a) for a in argv])
    except SystemExit as stop:  # argparse's usage errors
        code = stop.code
    err = capsys.readouterr().err
    return int(code), err


def hil_process(*argv: str, cwd: Path, timeout: float = 60.0) -> subprocess.CompletedProcess:
    """``python -m hil ARGV`` as a subprocess, for inputs that could block a reader forever."""
    env = {k: v for k, v in os.environ.items() if k not in ("CAN_INTERFACE", "CAN_CHANNEL")}
    return subprocess.run([sys.executable, "-m", "hil", *map(str, argv)], cwd=cwd,
                          capture_output=True, text=True, timeout=timeout, env=env,
                          stdin=subprocess.DEVNULL)


def assert_refused(code: int, err: str, *names: str) -> None:
    """Exit 3, no traceback, and the first error line names every one of ``names``."""
    assert code == 3, err
    assert "Traceback" not in err
    line = next(line for line in err.splitlines() if "error" in line)
    for name in names:
        assert name in line, (name, line)


@pytest.fixture(scope="session")
def good_run(tmp_path_factory) -> Path:
    """A real 16 s run folder (trace.csv, report.json, bus.blf) to copy and break: a step that
    judges the controller (record.longest_judged_hold_s), so a good run's files pass."""
    out = tmp_path_factory.mktemp("good") / "run"
    run_bench(RunOptions(scenario=str(QUICK_STEP), out_dir=out))
    return out


@pytest.fixture
def run_copy(good_run, tmp_path) -> Path:
    """A copy of :func:`good_run` a test may break."""
    folder = tmp_path / "run"
    shutil.copytree(good_run, folder)
    return folder
