"""``hil check LOG`` judges a bench's bus log by its bench config, as ``hil run`` would: the
defaults, then the file's limits, ``dbc`` and ``mapping``, then the command line; and says which
file it read. A run folder keeps the limits and protocol it was run with (its report.json)."""

from __future__ import annotations

import json
import shutil

import pytest

from hil.cli import main
from hil.paths import fixtures_dir
from hil.runner.run import RunOptions, run_bench
from tests.judged import QUICK_STEP


@pytest.fixture(scope="module")
def alt_run(tmp_path_factory):
    """A 16 s run with a step (one that judges the controller: record.longest_judged_hold_s) on
    the alternative DBC and mapping: its bus log speaks fixtures/vbs-alt.dbc."""
    out = tmp_path_factory.mktemp("alt") / "run"
    run_bench(RunOptions(scenario=str(QUICK_STEP), out_dir=out, dbc=fixtures_dir() / "vbs-alt.dbc",
                         mapping=fixtures_dir() / "vbs-alt.toml"))
    return out


@pytest.fixture
def bench(tmp_path, monkeypatch):
    monkeypatch.delenv("VBS_HIL_CONFIG", raising=False)
    monkeypatch.chdir(tmp_path)
    return tmp_path


def check(capsys, *argv) -> tuple[int, str, str]:
    code = main(["check", *map(str, argv)])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


#: Heartbeats come every 0.5 s and the longest gap in a 16 s log is 1 s: 0.8 s fails it.
STRICT = '[limits]\n"timing.heartbeat_period_max_s" = 0.8\n'


def test_a_bus_log_is_judged_by_the_bench_configs_limits(bench, capsys, good_run):
    (bench / "vbs-hil.toml").write_text(STRICT)
    code, out, err = check(capsys, good_run / "bus.blf", "--json", bench / "c.json")
    assert code == 1, out + err  # passed on the defaults' 1.5 s before
    assert f"bench config {bench / 'vbs-hil.toml'}" in out
    judged = {c["name"]: c for c in json.loads((bench / "c.json").read_text())["checks"]}
    assert judged["timing.heartbeat_period_max_s"]["outcome"] == "fail"
    # The command line wins over the file.
    code, out, _err = check(capsys, good_run / "bus.blf", "--limit",
                            "timing.heartbeat_period_max_s=2")
    assert code == 0, out


def test_a_bus_log_is_decoded_with_the_bench_configs_dbc(bench, capsys, alt_run):
    for name in ("vbs-alt.dbc", "vbs-alt.toml"):
        shutil.copy(fixtures_dir() / name, bench / name)
    (bench / "vbs-hil.toml").write_text('dbc = "vbs-alt.dbc"\nmapping = "vbs-alt.toml"\n')
    code, out, err = check(capsys, alt_run / "bus.blf")
    assert code == 0, out + err  # was exit 3: decoded with fixtures/vbs.dbc, no LoadCell in it
    assert "160 samples" in out and f"bench config {bench / 'vbs-hil.toml'}" in out
    # --dbc and --mapping still win: the default protocol finds nothing to judge.
    code, _out, err = check(capsys, alt_run / "bus.blf", "--dbc", fixtures_dir() / "vbs.dbc",
                            "--mapping", fixtures_dir() / "vbs.toml")
    assert code == 3 and "no LoadCell frame" in err


def test_a_bus_log_without_a_bench_config_says_so(bench, capsys, good_run, monkeypatch):
    monkeypatch.setenv("VBS_HIL_CONFIG", "none")
    code, out, _err = check(capsys, good_run / "bus.blf")
    assert code == 0 and "no bench config" in out


def test_a_run_folder_keeps_its_own_limits(bench, capsys, run_copy):
    # The run was judged by what its bench said then (report.json); today's file does not
    # change that verdict, and the output says whose limits these are.
    (bench / "vbs-hil.toml").write_text(STRICT)
    code, out, _err = check(capsys, run_copy)
    assert code == 0, out
    assert "same as the run's report.json" in out
    assert "the run's own limits and protocol (report.json)" in out


def test_a_bad_bench_config_stops_hil_check_of_a_log(bench, capsys, good_run):
    (bench / "vbs-hil.toml").write_text('[limits]\n"timing.nope" = 1\n')
    code, _out, err = check(capsys, good_run / "bus.blf")
    assert code == 3 and "vbs-hil.toml" in err and "limits.timing.nope" in err
    assert len(err.strip().splitlines()) == 1, err
