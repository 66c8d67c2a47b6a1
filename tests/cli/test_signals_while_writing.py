"""A SIGTERM that comes after a study finished, while ``hil sweep`` or ``hil tune`` prints and
writes what it found, is recorded, not raised: the files are written whole and the command exits
with the signal's code (143), as a SIGTERM during the study does.

Each command runs in its own process; the signal is sent from inside the step that prints the
results (the process signals itself there), the moment the old code let it kill the command
(sweep: silently, no --json) or raise KeyboardInterrupt (tune: exit 130, no --json)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

#: Runs ``hil <argv>`` with ``module.name`` wrapped to SIGTERM this process before it runs.
SIGNAL_INSIDE = """
import os, signal, sys
import {module} as target
from hil.cli import main

original = target.{name}

def signalled(*args, **kwargs):
    os.kill(os.getpid(), signal.SIGTERM)
    return original(*args, **kwargs)

target.{name} = signalled
sys.exit(main(sys.argv[1:]))
"""


def _run(tmp_path, module: str, name: str, argv: list[str]) -> subprocess.CompletedProcess:
    code = SIGNAL_INSIDE.format(module=module, name=name)
    return subprocess.run([sys.executable, "-c", code, *argv], cwd=tmp_path,
                          capture_output=True, text=True, timeout=300,
                          stdin=subprocess.DEVNULL)


@pytest.mark.slow
def test_a_sigterm_while_a_sweep_prints_its_table_still_writes_the_json(tmp_path):
    out = tmp_path / "sweep.json"
    done = _run(tmp_path, "hil.cli.sweep", "render_table",
                ["sweep", "--controller", "kf", "--deadband", "5", "--seeds", "1",
                 "--duration", "10", "--workers", "1", "--json", str(out)])
    assert done.returncode == 143, (done.returncode, done.stderr)
    assert "Traceback" not in done.stderr and "SIGTERM" in done.stderr
    sweep = json.loads(out.read_text())
    assert sweep["complete"] is True and sweep["cases_finished"] == 1
    assert not list(tmp_path.glob(".*.tmp"))


@pytest.mark.slow
def test_a_sigterm_while_tune_prints_its_answer_still_writes_the_json(tmp_path):
    out = tmp_path / "tune.json"
    done = _run(tmp_path, "hil.cli.tune", "render_curve",
                ["tune", "--controller", "kf", "--deadbands", "5", "--cases", "2",
                 "--batch", "2", "--duration", "10", "--workers", "1", "--json", str(out)])
    assert done.returncode == 143, (done.returncode, done.stderr)
    assert "Traceback" not in done.stderr and "SIGTERM" in done.stderr
    summary = json.loads(out.read_text())
    assert summary["cases_used"] == 2 and summary["interrupted"] is False
    assert "smallest stable deadband" in done.stdout
