"""Distributions, parameters and seeds of a Monte-Carlo study: validated like any config, drawn
the same whatever runs them."""

from __future__ import annotations

import statistics

import numpy as np
import pytest

from hil.cli import main
from hil.errors import ConfigError
from hil.runner.run import RunOptions, run_bench
from hil.study.definition import load_study
from hil.study.seeds import draw, draws
from hil.study.uncertainty import (
    Choice,
    Fixed,
    TruncatedNormal,
    Uniform,
    parse_uncertainty,
)

FULL = {
    "fill_rate_factor": {"uniform": [0.8, 1.2]},
    "vent_rate_factor": {"normal": [1.0, 0.1], "min": 0.7, "max": 1.3},
    "noise_sigma_lbf": {"values": [2.19, 3.0, 4.0]},
    "noise_ma_reduction": {"uniform": [0.5, 0.6]},
    "depth_m": {"values": [6.096, 20.0], "weights": [3, 1]},
    "payload_lbf": {"normal": [0.0, 2.0], "min": -5.0, "max": 5.0},
    "supply_pressure_bar": {"uniform": [150.0, 207.0]},
    "controller_latency_ms": 20,
}


def test_every_kind_of_distribution_parses_and_draws_inside_its_support():
    u = parse_uncertainty(FULL, source="s.toml")
    kinds = dict(u.distributions)
    assert isinstance(kinds["fill_rate_factor"], Uniform)
    assert isinstance(kinds["vent_rate_factor"], TruncatedNormal)
    assert isinstance(kinds["noise_sigma_lbf"], Choice)
    assert isinstance(kinds["controller_latency_ms"], Fixed)
    sample = draws(u, 5, range(400))
    for name, dist in u.distributions:
        low, high = dist.support()
        values = [d.parameters[name] for d in sample]
        assert all(low <= v <= high for v in values), name
    vent = [d.parameters["vent_rate_factor"] for d in sample]
    assert statistics.mean(vent) == pytest.approx(1.0, abs=0.02)
    assert statistics.stdev(vent) == pytest.approx(0.1, rel=0.15)  # barely truncated at 3 sd
    assert {d.parameters["noise_sigma_lbf"] for d in sample} == {2.19, 3.0, 4.0}
    deep = sum(d.parameters["depth_m"] == 20.0 for d in sample)
    assert 60 < deep < 140  # weight 1 of 4: about 100 of 400
    assert {d.parameters["controller_latency_ms"] for d in sample} == {20.0}


@pytest.mark.parametrize(("table", "field", "what"), [
    ({"fill_rate": 1.0}, "uncertainty.fill_rate", "unknown parameter"),
    ({"fill_rate_factor": {"uniform": [0.0, 1.0]}}, "uncertainty.fill_rate_factor.uniform",
     "> 0"),
    ({"fill_rate_factor": {"uniform": [1.2, 0.8]}}, "uncertainty.fill_rate_factor.uniform",
     "low < high"),
    ({"noise_sigma_lbf": {"normal": [2.0, 0.0]}}, "uncertainty.noise_sigma_lbf.normal[1]",
     "sd > 0"),
    ({"noise_sigma_lbf": {"normal": [2.0, 1.0], "max": 1.0}}, "uncertainty.noise_sigma_lbf",
     "min <= mean <= max"),
    ({"depth_m": {"values": []}}, "uncertainty.depth_m.values", "non-empty"),
    ({"depth_m": {"values": [1.0, 2.0], "weights": [1.0]}}, "uncertainty.depth_m.weights",
     "list of 2"),
    ({"depth_m": {"uniform": [1, 2], "sd": 3}}, "uncertainty.depth_m.sd", "unknown key"),
    ({"depth_m": {"uniform": [1, 2], "values": [3]}}, "uncertainty.depth_m", "exactly one"),
    ({"controller_latency_ms": "20"}, "uncertainty.controller_latency_ms", "a number"),
    ({"payload_lbf": 1e9}, "uncertainty.payload_lbf", "<= 10000"),
])
def test_a_bad_distribution_is_refused_naming_the_file_and_key(table, field, what):
    with pytest.raises(ConfigError) as caught:
        parse_uncertainty(table, source="study.toml")
    message = str(caught.value)
    assert message.startswith(f"study.toml: {field}:"), message
    assert what in message and "\n" not in message


def test_hil_sweep_refuses_a_bad_study_file_in_one_line_with_exit_3(tmp_path, capsys):
    study = tmp_path / "study.toml"
    study.write_text("cases = 2\n[uncertainty]\nfill_rate_factor = { uniform = [0.8, 20] }\n")
    assert main(["sweep", "--study", str(study)]) == 3
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "Traceback" not in err
    assert f"{study}: uncertainty.fill_rate_factor.uniform: got 20" in err
    study.write_text("cases = 2\ncontroler = ['kf']\n")
    assert main(["sweep", "--study", str(study)]) == 3
    assert f"{study}: controler: unknown key" in capsys.readouterr().err


def test_a_scenario_may_carry_its_uncertainty_and_bad_ones_are_refused(tmp_path):
    good = tmp_path / "good.toml"
    good.write_text('duration_s = 30\n[uncertainty]\ndepth_m = { uniform = [5.0, 7.0] }\n')
    from hil.scenarios import load_scenario

    assert load_scenario(good).uncertainty.names == ["depth_m"]
    bad = tmp_path / "bad.toml"
    bad.write_text('duration_s = 30\n[uncertainty]\ndepth_m = { uniform = [5.0, 1e6] }\n')
    with pytest.raises(ConfigError, match=r"bad.toml: uncertainty.depth_m.uniform: got"):
        load_scenario(bad)


def test_a_study_some_of_whose_draws_cannot_run_is_refused_before_it_starts(tmp_path, capsys):
    # 2 bar of supply cannot fill a chamber at 20 m (3 bar ambient): the corner is refused.
    study = tmp_path / "study.toml"
    study.write_text("cases = 2\n[uncertainty]\ndepth_m = { uniform = [5.0, 20.0] }\n"
                     "supply_pressure_bar = { uniform = [2.0, 200.0] }\n")
    assert main(["sweep", "--study", str(study), "--duration", "5"]) == 3
    err = capsys.readouterr().err
    assert "some draws cannot run" in err and "depth_m=20" in err
    assert "supply_pressure_bar=2" in err


def test_each_draw_is_the_root_seeds_spawned_child_whatever_the_study_size():
    u = parse_uncertainty({"fill_rate_factor": {"uniform": [0.8, 1.2]}})
    children = np.random.SeedSequence(42).spawn(10)
    for j in (0, 3, 9):
        noise = children[j].spawn(2)[0]
        assert draw(u, 42, j).seed == int(noise.generate_state(1, np.uint32)[0])
    assert draws(u, 42, range(10))[7] == draws(u, 42, range(100))[7] == draw(u, 42, 7)
    assert draw(u, 42, 7) != draw(u, 43, 7)
    assert len({d.seed for d in draws(u, 42, range(200))}) == 200


def test_adding_a_distribution_leaves_the_others_draws_alone():
    one = parse_uncertainty({"fill_rate_factor": {"uniform": [0.8, 1.2]}})
    two = parse_uncertainty({"fill_rate_factor": {"uniform": [0.8, 1.2]},
                             "noise_sigma_lbf": {"uniform": [1.0, 3.0]}})
    for j in range(20):
        a, b = draw(one, 1, j), draw(two, 1, j)
        assert a.seed == b.seed
        assert a.parameters["fill_rate_factor"] == b.parameters["fill_rate_factor"]


def _fill_rate_lbf_per_s(result) -> float:
    """The reaction force's fall per second while the fill valve stays open."""
    record = result.loop.record
    fill = np.asarray(record.fill, bool)
    both = fill[:-1] & fill[1:]
    return float(np.median(-np.diff(record.force_true_lbf)[both] / record.sample_period_s))


def test_overrides_change_the_plant_and_report_says_which():
    nominal = run_bench(RunOptions(controller="kf", deadband_lbf=2.5, duration_s=120, seed=3))
    slow = run_bench(RunOptions(controller="kf", deadband_lbf=2.5, duration_s=120, seed=3,
                                overrides={"fill_rate_factor": 0.5, "payload_lbf": 4.0}))
    assert nominal.report["parameters"] == {}
    assert slow.report["parameters"] == {"fill_rate_factor": 0.5, "payload_lbf": 4.0}
    assert _fill_rate_lbf_per_s(nominal) == pytest.approx(6.0)
    assert _fill_rate_lbf_per_s(slow) == pytest.approx(3.0)
    # The payload is there from the first sample: 4 lbf more on the seabed.
    assert slow.loop.record.wet_weight_lbf[0] == pytest.approx(
        nominal.loop.record.wet_weight_lbf[0] + 4.0)
    latency = run_bench(RunOptions(controller="kf", duration_s=10,
                                   overrides={"controller_latency_ms": 40.0}))
    assert latency.report["controller_latency_s"] == pytest.approx(0.04)


def test_an_override_the_scenario_cannot_take_is_refused():
    with pytest.raises(ConfigError, match="depth_profile_m"):
        run_bench(RunOptions(scenario="seafloor", duration_s=5, overrides={"depth_m": 9.0}))
    with pytest.raises(ConfigError, match="wet weight"):
        run_bench(RunOptions(duration_s=5, overrides={"payload_lbf": -100.0}))


def test_a_study_file_gives_the_sweeps_settings(tmp_path):
    scen = tmp_path / "mine.toml"
    scen.write_text("duration_s = 30\n")
    study = tmp_path / "study.toml"
    study.write_text('scenario = "mine.toml"\ncontrollers = ["kf"]\ndeadbands_lbf = [2.5, 1]\n'
                     "cases = 7\nroot_seed = 9\nduration_s = 12\n"
                     "[uncertainty]\nnoise_sigma_lbf = 3.0\n")
    loaded = load_study(study)
    assert loaded.scenario == str(scen)  # relative to the study file
    assert (loaded.controllers, loaded.deadbands_lbf, loaded.cases, loaded.root_seed,
            loaded.duration_s) == (["kf"], [2.5, 1.0], 7, 9, 12.0)
    assert loaded.uncertainty.to_dict() == {"noise_sigma_lbf": {"fixed": 3.0}}


def test_the_shipped_study_files_load_and_every_draw_can_run():
    from hil.paths import fixtures_dir
    from hil.plant.profile import load_plant_profile
    from hil.scenarios import load_scenario
    from hil.study.parameters import check_corners

    files = sorted((fixtures_dir() / "studies").glob("*.toml"))
    assert files
    for path in files:
        study = load_study(path)
        scenario = load_scenario(study.scenario)
        check_corners(load_plant_profile(scenario.plant),
                      {n: d.support() for n, d in study.uncertainty.distributions},
                      source=str(path))


def test_progress_is_a_bar_on_a_terminal_and_plain_lines_in_a_pipe():
    import io

    from rich.console import Console

    from hil.study.engine import CaseResult, StudyCase
    from hil.study.progress import StudyProgress

    case = StudyCase("paper-step", "kf", 2.5, 1)
    for terminal in (True, False):
        out = io.StringIO()
        console = Console(file=out, force_terminal=terminal, width=120)
        with StudyProgress(4, done=1, failed=1, console=console, interval_s=0.0) as bar:
            bar.update(CaseResult(case, "pass"))
            bar.update(CaseResult(case, "fail"))
        text = out.getvalue()
        if terminal:
            assert "\x1b[" in text and "3/4" in text and "2 not passed" in text
        else:
            assert "\x1b[" not in text
            assert "study: 3/4 cases (75 %), 2 not passed" in text and "ETA" in text
