"""Inputs a review found passed over or crashing: each is now a one-line error (exit 3)."""

from __future__ import annotations

import pytest

from hil.checks import resolve_limits
from hil.cli import main
from hil.errors import ConfigError
from hil.protocol.contract import _REPLY_CHECKS


@pytest.fixture
def here(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("VBS_HIL_CONFIG", raising=False)
    return tmp_path


def test_a_broken_pyproject_holding_the_bench_table_is_an_error_not_no_config(here, capsys):
    # Passed over, the bench ran the stub for the board at the default limits.
    (here / "pyproject.toml").write_text(
        'version = 1.0.0\n[tool.vbs-hil]\ncontroller = "external"\n')
    assert main(["config"]) == 3
    err = capsys.readouterr().err
    assert "pyproject.toml" in err and "Traceback" not in err


def test_a_broken_pyproject_without_the_table_is_not_ours(here, capsys):
    (here / "pyproject.toml").write_text("version = 1.0.0\n")
    assert main(["config"]) == 0


def test_out_naming_a_file_is_an_error_not_a_traceback(here, capsys):
    (here / "vbs-hil.toml").write_text('out = "vbs-hil.toml"\n')
    assert main(["run", "--duration", "1", "--no-dashboard"]) == 3
    err = capsys.readouterr().err
    assert "out" in err and "is a file" in err and "Traceback" not in err


def test_a_stub_timeout_of_zero_is_refused(here, capsys):
    with pytest.raises(SystemExit) as stopped:  # argparse's way out, with the CLI's code
        main(["config", "--stub-timeout", "0"])
    assert stopped.value.code == 3
    assert "--stub-timeout" in capsys.readouterr().err


def test_the_receive_drop_limit_cannot_be_loosened():
    with pytest.raises(ConfigError, match="cannot be set"):
        resolve_limits({"bus.receive_dropped_frames": 100})
    assert resolve_limits({"bus.receive_dropped_frames": 0})  # its own bound is no loosening


def test_the_event_contract_leaves_the_bench_late_count_unjudged():
    assert "timing.missed_while_bench_late" in _REPLY_CHECKS
