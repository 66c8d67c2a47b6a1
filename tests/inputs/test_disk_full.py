"""A disk that fills up mid-run: a clear message, a verdict that is no pass, no .tmp left."""

from __future__ import annotations

import json
import subprocess

import pytest

from hil import report as hil_report
from tests.inputs.conftest import hil


@pytest.fixture
def small_tmpfs(tmp_path):
    mount = tmp_path / "tmpfs"
    mount.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mount)],
                          capture_output=True, text=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a 64 kB tmpfs here (needs root): {done.stderr.strip()}")
    try:
        yield mount
    finally:
        # lazy: a run that crashed may still hold a file open there
        subprocess.run(["umount", "-l", str(mount)], check=False, capture_output=True)


def test_disk_full_mid_run_is_said_and_is_no_pass(small_tmpfs, capsys, monkeypatch):
    monkeypatch.setattr(hil_report, "report_after_run", lambda *a, **k: None)
    out = small_tmpfs / "run"
    # 120 s at 10 Hz is some 180 kB of trace: the 64 kB disk fills a third of the way in.
    code, err = hil(capsys, "run", "--duration", "120", "--no-dashboard", "--out", out)
    assert code == 2, err  # inconclusive: the stub holds the band, so the judgement alone passes
    assert "Traceback" not in err
    line = next(line for line in err.splitlines() if "error" in line)
    assert "No space left on device" in line and "incomplete" in line and str(out) in line
    assert not list(out.glob("*.tmp"))
    # never half a report: the start-of-run report stays, saying the run never finished
    assert json.loads((out / "report.json").read_text())["verdict"] == "incomplete"
