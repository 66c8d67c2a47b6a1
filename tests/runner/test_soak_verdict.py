"""bench/soak.py judges the run's verdict too: a soak whose run did not pass its checks (here a
few seconds of long-mission: it fails its time-in-band or is too short to judge) must not read
as a good soak, however little its RSS grew."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

SOAK = Path(__file__).resolve().parents[2] / "bench" / "soak.py"


@pytest.mark.wallclock
def test_a_soak_whose_run_did_not_pass_is_a_failed_soak():
    done = subprocess.run([sys.executable, str(SOAK), "--duration", "3", "--every", "1"],
                          capture_output=True, text=True, timeout=120)
    out = done.stdout
    verdict = re.search(r"; verdict (\w+);", out)
    assert verdict and verdict.group(1) != "pass", out + done.stderr  # the case this is about
    assert done.returncode == 1, out
    assert f"soak: FAIL: verdict {verdict.group(1)}" in out and "soak: PASS" not in out
