"""Numbers from the environment reach the CI scripts' shell arithmetic only as digits.

No test here boots the guest: ``ci/env-number.sh`` is sourced on its own, and
``ci/vcan-stage.sh`` runs with ``VBS_VCAN_CHECK_SETTINGS=1``, which stops after the settings.
"""

from __future__ import annotations

import os
import re
import subprocess
from pathlib import Path

import pytest

CI = Path(__file__).resolve().parents[2] / "ci"


def _crafted(marker: Path) -> str:
    """A value that runs ``touch marker`` if bash evaluates it in arithmetic."""
    return f"a[$(touch {marker})]"


def _bash(script: str, **env: str) -> subprocess.CompletedProcess:
    return subprocess.run(["bash", "-c", script], capture_output=True, text=True, timeout=60,
                          env={**os.environ, **env}, cwd=CI.parent)


def test_the_crafted_value_does_run_a_command_in_shell_arithmetic(tmp_path):
    # The premise: what ci/vcan-stage.sh used to do with VBS_VCAN_TIMEOUT.
    marker = tmp_path / "pwned"
    _bash('TIMEOUT=${VBS_VCAN_TIMEOUT:-900}; echo $((TIMEOUT > 300 ? 1 : 0))',
          VBS_VCAN_TIMEOUT=_crafted(marker))
    assert marker.exists()


@pytest.mark.parametrize("value", ["a[$(touch {m})]", "$(touch {m})", "`touch {m}`", "12abc",
                                   "-5", "0x10", "1e3", " 60", "60 ", "0", "99999999999"])
def test_env_number_refuses_anything_but_digits_in_range_and_runs_nothing(tmp_path, value):
    marker = tmp_path / "pwned"
    done = _bash("source ci/env-number.sh; env_number VBS_VCAN_TIMEOUT 900 1 86400",
                 VBS_VCAN_TIMEOUT=value.format(m=marker))
    assert done.returncode == 2, done
    assert done.stdout == ""
    assert "VBS_VCAN_TIMEOUT=" in done.stderr and done.stderr.count("\n") == 1
    assert not marker.exists()


@pytest.mark.parametrize(("value", "expected"), [("", "900"), ("1800", "1800"), ("0900", "900"),
                                                 ("1", "1"), ("86400", "86400")])
def test_env_number_passes_a_number_through(value, expected):
    done = _bash("source ci/env-number.sh; env_number VBS_VCAN_TIMEOUT 900 1 86400",
                 VBS_VCAN_TIMEOUT=value)
    assert (done.returncode, done.stdout, done.stderr) == (0, expected + "\n", "")


def test_vcan_stage_checks_its_settings_before_anything_runs(tmp_path):
    stage = CI / "vcan-stage.sh"
    # Without the check-only switch this script installs packages and boots qemu: never run it
    # here unless it has the switch.
    assert "VBS_VCAN_CHECK_SETTINGS" in stage.read_text()
    marker = tmp_path / "pwned"
    results = tmp_path / "results"
    done = subprocess.run(["bash", str(stage)], capture_output=True, text=True, timeout=60,
                          env={**os.environ, "VBS_VCAN_CHECK_SETTINGS": "1",
                               "VBS_VCAN_RESULTS": str(results),
                               "VBS_VCAN_TIMEOUT": _crafted(marker)})
    assert done.returncode == 2, done
    assert "vcan-stage.sh: VBS_VCAN_TIMEOUT=" in done.stderr
    assert "is not a whole number" in done.stderr
    assert not marker.exists() and not results.exists()
    good = subprocess.run(["bash", str(stage)], capture_output=True, text=True, timeout=60,
                          env={**os.environ, "VBS_VCAN_CHECK_SETTINGS": "1",
                               "VBS_VCAN_RESULTS": str(results), "VBS_VCAN_TIMEOUT": "1200"})
    assert good.returncode == 0, good
    assert good.stdout.startswith("VBS_VCAN_TIMEOUT=1200 ")
    assert not results.exists()


def test_no_ci_script_takes_a_number_from_the_environment_unchecked():
    # A numeric default (${VBS_X:-900}) marks a number: it must come through env_number.
    for script in CI.glob("*.sh"):
        unchecked = re.findall(r"\$\{([A-Z_][A-Z0-9_]*):-[0-9]+\}", script.read_text())
        assert not unchecked, f"{script.name}: {unchecked} not checked with env_number"
