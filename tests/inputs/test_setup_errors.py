"""Every setup error is found before the bus opens and leaves no files: no --out folder, no
half-written trace or bus log."""

from __future__ import annotations

import pytest

from hil.errors import HilError
from hil.runner.run import RunOptions, run_bench
from tests.inputs.conftest import assert_refused, hil


@pytest.mark.parametrize(("extra", "culprit"), [
    (["--deadband", "101"], "--deadband"),
    (["--bus-log", "bus.txt"], "--bus-log"),  # python-can writes .txt but cannot read it
    (["--bus-log", "bus.xyz"], "--bus-log"),
    (["--bus-log", "../escape.blf"], "--bus-log"),  # would be written outside --out
    (["--duration", "0.05"], "--duration"),
    (["--bus", "virtual:x@500k"], "virtual:x@500k"),
    (["--bus", "slcan:/dev/ttyBADINPUT0"], "/dev/ttyBADINPUT0"),  # the bus cannot open
    (["--bus", "nosuch:x"], "nosuch"),
])
def test_setup_errors_leave_no_files(capsys, tmp_path, monkeypatch, extra, culprit):
    pytest.importorskip("serial")
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "a" / "b" / "out"
    code, err = hil(capsys, "run", "--no-dashboard", "--duration", "1", "--out", out, *extra)
    assert_refused(code, err, culprit)
    assert list(tmp_path.iterdir()) == []


def test_setpoint_outside_the_dbc_is_refused_before_the_bus(tmp_path):
    scenario = tmp_path / "high.toml"
    scenario.write_text("[setpoint]\nhigh_lbf = 400\n")
    out = tmp_path / "out"
    with pytest.raises(HilError, match="Setpoint_lbf range"):
        run_bench(RunOptions(scenario=scenario, out_dir=out, duration_s=1))
    assert not out.exists()


def test_a_bus_that_fails_keeps_a_folder_that_was_there(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "mine.txt").write_text("the user's\n")
    pytest.importorskip("serial")
    with pytest.raises(HilError):
        run_bench(RunOptions(bus="slcan:/dev/ttyBADINPUT0", controller="external",
                             out_dir=out, duration_s=1))
    assert sorted(p.name for p in out.iterdir()) == ["mine.txt"]
