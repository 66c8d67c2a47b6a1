"""Bad plant profiles are refused with the file, the field and what is allowed."""

from __future__ import annotations

import dataclasses
import tomllib

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.config import from_table
from hil.errors import ConfigError
from hil.plant.profile import FillProfile, PlantProfile, load_plant_profile
from hil.sensors.profile import NoiseProfile


def write(tmp_path, text):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    ("text", "field", "allowed"),
    [
        ("[fill]\nrate_lbf_per_s = -6.0\n", "fill.rate_lbf_per_s", "> 0"),
        ("[vent]\nrate_lbf_per_s = 0\n", "vent.rate_lbf_per_s", "> 0"),
        ("[fill]\nrate_lbs = 6.0\n", "fill.rate_lbs", "allowed here: model, rate_lbf_per_s"),
        ("[fill]\nrate_lbf_per_s = 'fast'\n", "fill.rate_lbf_per_s", "expected a number"),
        ("[fill]\nmodel = 'pump'\n", "fill.model", "one of 'constant', 'regulated'"),
        ("[chamber]\ninitial_volume_l = 40.0\n", "chamber.initial_volume_l", "does not fit"),
        ("[cylinder]\ninitial_pressure_bar = 1.2\n", "cylinder.initial_pressure_bar",
         "more than the ambient pressure"),
        ("[fill]\nmodel = 'regulated'\nregulator_pressure_bar = 250.0\n",
         "fill.regulator_pressure_bar", "needs at least"),
        ("[loadcell]\nrange_min_lbf = 10.0\nrange_max_lbf = 5.0\n", "loadcell.range_min_lbf",
         "must be below"),
        ("[loadcell.noise]\nma_window = 2.5\n", "loadcell.noise.ma_window", "expected an integer"),
        ("[loadcell.noise]\ntones = [[-1.0, 2.0]]\n", "loadcell.noise.tones[0]",
         "0 < frequency_hz"),
        ("[loadcell.noise]\nsigma_lbf = true\n", "loadcell.noise.sigma_lbf", "expected a number"),
        ("wet_weight_lbf = 60\n", "wet_weight_lbf", "allowed here:"),
    ],
)
def test_bad_profiles_name_file_field_and_allowed(tmp_path, text, field, allowed):
    path = write(tmp_path, text)
    with pytest.raises(ConfigError) as caught:
        load_plant_profile(path)
    message = str(caught.value)
    assert str(path) in message
    assert f": {field}:" in message
    assert allowed in message


def test_toml_syntax_error_names_the_file(tmp_path):
    path = write(tmp_path, "[fill\n")
    with pytest.raises(ConfigError, match=r"bad\.toml: not valid TOML"):
        load_plant_profile(path)


def test_unknown_profile_name_lists_the_known_ones():
    with pytest.raises(ConfigError, match="known: field, paper"):
        load_plant_profile("nonesuch")


def test_shipped_profiles_load():
    assert load_plant_profile("paper").fill.model == "constant"
    assert load_plant_profile("field").vent.model == "gas_head"


toml_values = st.one_of(
    st.integers(-10**6, 10**6),
    st.floats(allow_nan=False, allow_infinity=False, width=32),
    st.booleans(),
    st.text(max_size=5),
    st.lists(st.integers(-3, 3), max_size=3),
)


@settings(max_examples=300, deadline=None)
@given(
    section=st.sampled_from([f.name for f in dataclasses.fields(PlantProfile) if f.name != "name"]),
    key=st.one_of(st.text(min_size=1, max_size=12), st.sampled_from(
        ["rate_lbf_per_s", "model", "depth_m", "volume_max_l", "initial_volume_l", "sigma_lbf",
         "wet_weight_lbf", "max_step_s", "sample_rate_hz", "initial_pressure_bar"])),
    value=toml_values,
)
def test_validators_accept_or_refuse_cleanly(section, key, value):
    """Whatever a user writes, the answer is a profile or a ConfigError naming the field."""
    table = {section: {key: value}}
    try:
        profile = from_table(PlantProfile, table, source="prop.toml")
    except ConfigError as error:
        assert str(error).startswith("prop.toml: ")
        assert error.field and error.field.startswith(section)
    else:
        assert isinstance(profile, PlantProfile)


@settings(max_examples=200, deadline=None)
@given(rate=st.floats(allow_nan=True, allow_infinity=True))
def test_fill_rate_limits(rate):
    try:
        fill = from_table(FillProfile, {"rate_lbf_per_s": rate})
    except ConfigError as error:
        assert error.field == "rate_lbf_per_s"
        assert not (0 < rate <= 1000)  # the plausible range of a valve (lbf/s)
    else:
        assert 0 < fill.rate_lbf_per_s == rate <= 1000


@settings(max_examples=100, deadline=None)
@given(reduction=st.floats(0.001, 0.999))
def test_noise_profile_reduction_is_validated_by_calibration(reduction):
    from hil.sensors.noise import calibrate_ar1

    profile = from_table(NoiseProfile, {"ma_reduction": reduction})
    try:
        ar1 = calibrate_ar1(profile.sigma_lbf, profile.ma_window, profile.ma_reduction)
    except ConfigError as error:
        assert "ma_reduction" in str(error)
    else:
        assert -1 < ar1.phi < 1


def test_round_trip_of_a_written_profile(tmp_path):
    path = write(tmp_path, "[fill]\nrate_lbf_per_s = 4.5\n[loadcell.noise]\nmodel = 'white'\n")
    profile = load_plant_profile(path)
    assert profile.fill.rate_lbf_per_s == 4.5
    assert profile.loadcell.noise.model == "white"
    assert tomllib.loads(path.read_text())["fill"]["rate_lbf_per_s"] == 4.5
