"""Every physical parameter has a plausible, finite range, stated in the error: a number that
passes "> 0" can still overflow the physics (wet_weight_lbf = 1e308)."""

from __future__ import annotations

import pytest

from hil.errors import ConfigError
from hil.plant.profile import load_plant_profile
from hil.protocol import load_codec
from hil.scenarios import MAX_SAMPLES, check_run_fits, load_scenario
from tests.inputs.conftest import assert_refused, hil

PLANT = [
    ("[vehicle]\nwet_weight_lbf = 1e308", "vehicle.wet_weight_lbf", "<= 10000"),
    ("[environment]\ndepth_m = 1e308", "environment.depth_m", "<= 11000"),
    ("[chamber]\nvolume_max_l = 1e308", "chamber.volume_max_l", "<= 10000"),
    ("[cylinder]\nwater_volume_l = 1e308", "cylinder.water_volume_l", "<= 1000"),
    ("[cylinder]\ninitial_pressure_bar = 1e308", "cylinder.initial_pressure_bar", "<= 1000"),
    ("[fill]\nrate_lbf_per_s = 1e308", "fill.rate_lbf_per_s", "<= 1000"),
    ("[fill]\nreference_depth_m = 1e308", "fill.reference_depth_m", "<= 11000"),
    ("[fill]\nregulator_pressure_bar = 1e308", "fill.regulator_pressure_bar", "<= 1000"),
    ("[vent]\nrate_lbf_per_s = 1e308", "vent.rate_lbf_per_s", "<= 1000"),
    ("[vent]\nreference_volume_l = 1e308", "vent.reference_volume_l", "<= 10000"),
    ("[loadcell]\nrange_max_lbf = 1e308", "loadcell.range_max_lbf", "<= 100000"),
    ("[loadcell]\nrange_min_lbf = -1e308", "loadcell.range_min_lbf", ">= -100000"),
    ("[loadcell]\nlowpass_cutoff_hz = 1e308", "loadcell.lowpass_cutoff_hz", "<= 100000"),
    ("[loadcell.noise]\ntones = [[1e308, 1]]", "loadcell.noise.tones[0]", "<= 100000"),
    ("[loadcell.noise]\nmotors_on_s = [[0, 1e308]]", "loadcell.noise.motors_on_s[0]",
     "<= 604800"),
]


@pytest.mark.parametrize(("body", "field", "allowed"), PLANT, ids=[p[1] for p in PLANT])
def test_plant_profile_bounds(tmp_path, body, field, allowed):
    path = tmp_path / "plant.toml"
    path.write_text(body + "\n")
    with pytest.raises(ConfigError) as info:
        load_plant_profile(path)
    assert info.value.field == field
    assert allowed in str(info.value) and str(path) in str(info.value)


SCENARIO = [
    ("[setpoint]\nhigh_lbf = 1e308", "setpoint.high_lbf", "<= 100000"),
    ("[setpoint]\nperiod_s = 1e-300", "setpoint.period_s", ">= 0.01"),
    ("[setpoint]\nkind = 'steps'\nsteps = [[0, 1e308]]", "setpoint.steps[0]", "100000"),
    ("[setpoint]\nkind = 'steps'\nsteps = [[0, 1], [1e308, 2]]", "setpoint.steps[1]", "604800"),
    ("[disturbances]\ndepth_profile_m = [[0, 6], [1, 1e308]]",
     "disturbances.depth_profile_m[1]", "11000"),
    ("[disturbances]\ndepth_profile_m = [[0, 6], [1e308, 7]]",
     "disturbances.depth_profile_m[1]", "604800"),
    ("[disturbances]\npayload_changes_lbf = [[1, 1e308]]",
     "disturbances.payload_changes_lbf[0]", "10000"),
    ("deadband_lbf = 101", "deadband_lbf", "<= 100"),
    ("duration_s = 1e308", "duration_s", "<= 604800"),
]


@pytest.mark.parametrize(("body", "field", "allowed"), SCENARIO, ids=[s[1] for s in SCENARIO])
def test_scenario_bounds(tmp_path, body, field, allowed):
    path = tmp_path / "scenario.toml"
    path.write_text(body + "\n")
    with pytest.raises(ConfigError) as info:
        load_scenario(path)
    assert info.value.field == field
    assert allowed in str(info.value) and str(path) in str(info.value)


def test_run_size_is_checked_before_anything_runs():
    scenario = load_scenario("paper-step")
    codec = load_codec()
    assert check_run_fits(scenario, 10.0, 5.0, codec) == 3150
    short = scenario.__class__(**{**scenario.__dict__, "duration_s": 0.05})
    with pytest.raises(ConfigError, match=r"not one load-cell sample; expected a duration of at "
                                          r"least 0\.1 s"):
        check_run_fits(short, 10.0, 5.0, codec)
    with pytest.raises(ConfigError, match=f"at most {MAX_SAMPLES:,}"):
        check_run_fits(scenario, 10_000.0 * 10, 5.0, codec)  # 31.5 million samples
    high = scenario.__class__(**{**scenario.__dict__, "setpoint": scenario.setpoint.__class__(
        high_lbf=400.0)})
    with pytest.raises(ConfigError, match=r"setpoint 400 lbf is outside the DBC's Setpoint_lbf "
                                          r"range \[-327\.68, 327\.67\]"):
        check_run_fits(high, 10.0, 5.0, codec)
    with pytest.raises(ConfigError, match="Deadband_lbf range"):
        check_run_fits(scenario, 10.0, 0.001, codec)


CLI = [
    (["--latency-ms", "1e308"], "--latency-ms", "<= 1000 ms"),
    (["--latency-ms", "-1"], "--latency-ms", ">= 0"),
    (["--duration", "1e308"], "--duration", "<= 604800 s"),
    (["--duration", "0.05"], "--duration", "at least 0.1 s"),
    (["--deadband", "101"], "--deadband", "<= 100 lbf"),
    (["--deadband", "1e-300"], "--deadband", ">= 0.01"),
    (["--seed", str(2**70)], "--seed", "<= 18446744073709551615"),
    (["--bus", "virtual:x@500000"], "virtual:x@500000", "has no bit rate"),
    (["--bus", "udp_multicast:239.74.163.2@1M"], "udp_multicast", "has no bit rate"),
    (["--bus", "slcan:/dev/x@99999999999k"], "slcan:/dev/x", "<= 10_000_000"),
]


@pytest.mark.parametrize(("extra", "culprit", "allowed"), CLI, ids=[c[0][0] + " " + c[0][1]
                                                                    for c in CLI])
def test_run_options_bounds(capsys, tmp_path, monkeypatch, extra, culprit, allowed):
    monkeypatch.chdir(tmp_path)
    code, err = hil(capsys, "run", "--no-dashboard", "--out", tmp_path / "out", *extra)
    assert_refused(code, err, culprit, allowed)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(("argv", "culprit"), [
    (["sweep", "--seeds", str(10**9)], "--seeds"),
    (["sweep", "--workers", str(10**6)], "--workers"),
    (["sweep", "--deadband", "1e308"], "--deadband"),
    (["sweep", "--deadband", "nan"], "--deadband"),
    (["devices", "--timeout", "1e308"], "--timeout"),
    (["devices", "--timeout", "nan"], "--timeout"),
    (["replay", "x.blf", "--skip", "1e308"], "--skip"),
    (["watch", "--duration", "1e308"], "--duration"),
])
def test_other_options_bounds(capsys, argv, culprit):
    code, err = hil(capsys, *argv)
    assert_refused(code, err, culprit)


def test_a_bit_rate_too_long_for_a_float_is_refused_not_an_overflow():
    from hil.bus.open import BusSpecError, parse_bus_spec

    with pytest.raises(BusSpecError, match="<= 10_000_000 bit/s"):
        parse_bus_spec("slcan:/dev/ttyACM0@" + "9" * 400)
