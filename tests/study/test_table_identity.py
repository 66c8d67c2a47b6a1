"""A resumed results table must be the same study: the same scenario, plant, DBC and mapping
by content, not by name. Editing the scenario file between two runs and resuming would
otherwise judge one verdict on rows of two studies."""

from __future__ import annotations

import shutil

import pytest

from hil.cli import main
from hil.errors import ConfigError
from hil.paths import fixtures_dir
from hil.runner.sweep import run_sweep

SCENARIO = """\
description = "a short step for the table's identity"
plant = "{plant}"
duration_s = 8.0
deadband_lbf = 2.5

[setpoint]
kind = "square"
low_lbf = 15.0
high_lbf = {high}
period_s = 4.0
start = "high"
"""


def _study(tmp_path):
    plant = tmp_path / "plant.toml"
    shutil.copy(fixtures_dir() / "plants" / "paper.toml", plant)
    scenario = tmp_path / "mission.toml"
    scenario.write_text(SCENARIO.format(plant=plant, high=45.0))
    return scenario, plant


def _sweep(scenario, table, **kw):
    return run_sweep(["kf"], [2.5], 1, scenario=str(scenario), table=str(table), workers=1,
                     **kw)


def test_an_unchanged_study_resumes(tmp_path):
    scenario, _ = _study(tmp_path)
    table = tmp_path / "t.jsonl"
    _sweep(scenario, table)
    again = _sweep(scenario, table, resume=True)
    assert again["complete"] and again["cases_finished"] == 1


def test_an_edited_scenario_file_is_another_study(tmp_path):
    scenario, _ = _study(tmp_path)
    table = tmp_path / "t.jsonl"
    _sweep(scenario, table)
    scenario.write_text(SCENARIO.format(plant=tmp_path / "plant.toml", high=40.0))
    with pytest.raises(ConfigError, match=r"another study.*scenario file .*mission\.toml"):
        _sweep(scenario, table, resume=True)


def test_an_edited_plant_profile_is_another_study(tmp_path):
    scenario, plant = _study(tmp_path)
    table = tmp_path / "t.jsonl"
    _sweep(scenario, table)
    plant.write_text(plant.read_text() + "\n# edited\n")
    with pytest.raises(ConfigError, match=r"another study.*plant profile .*plant\.toml"):
        _sweep(scenario, table, resume=True)


def test_the_cli_refuses_an_edited_scenario_in_one_line_exit_3(tmp_path, capsys):
    scenario, _ = _study(tmp_path)
    table = tmp_path / "t.jsonl"
    args = ["sweep", "--scenario", str(scenario), "--controller", "kf", "--deadband", "2.5",
            "--seeds", "1", "--workers", "1", "--table", str(table)]
    # Its 4 s holds are too short to judge settling (inconclusive, exit 2): what matters here is
    # that the table was written, and what a resume of an edited study says.
    assert main(args) in (0, 2) and table.stat().st_size > 0
    capsys.readouterr()
    scenario.write_text(SCENARIO.format(plant=tmp_path / "plant.toml", high=40.0))
    assert main([*args, "--resume"]) == 3
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert "t.jsonl" in err and "scenario file" in err and "changed" in err


def test_other_code_or_a_table_without_digests_is_another_study():
    from hil.study.identity import difference

    files = {"DBC": {"path": "a.dbc", "sha256": "1" * 64}}
    ours = {"scenario": "s", "files": files, "versions": {"vbs-hil": "0.2.0", "numpy": "2"}}
    assert difference(ours, ours) is None
    moved = {**ours, "files": {"DBC": {"path": "b.dbc", "sha256": "1" * 64}}}
    assert difference(moved, ours) is None  # the same bytes elsewhere: the same study
    older = {**ours, "versions": {"vbs-hil": "0.1.0", "numpy": "2"}}
    assert difference(older, ours) == "versions.vbs-hil: '0.1.0' there, '0.2.0' now"
    assert "no file digests" in difference({"scenario": "s"}, ours)
