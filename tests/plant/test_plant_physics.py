"""The plant against hand figures, closed forms and conservation."""

from __future__ import annotations

import dataclasses
import itertools
import math
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.plant import gas
from hil.plant.disturbances import Disturbances
from hil.plant.model import PlantModel
from hil.plant.profile import load_plant_profile
from hil.units import celsius_to_kelvin, ft_to_m, lbf_to_n, n_to_lbf

T_K = celsius_to_kelvin(20.0)
RHO = 1025.0
P_20FT = gas.ambient_pressure_pa(ft_to_m(20.0), RHO)
#: One float64 rounding's relative error at most (round to nearest: half the machine epsilon).
UNIT_ROUNDOFF = sys.float_info.epsilon / 2
#: Roundings per integration step that move air between the accounts: chamber + filled,
#: - vented; cylinder - filled; vented + vented; on a spill, spilled + chamber, - cap. The
#: amounts themselves cancel exactly (one float leaves one account and enters another), and
#: every rounded result is at most the total air mass M (the accounts are >= 0 and add up to M),
#: so each rounding moves at most UNIT_ROUNDOFF·M out of thin air.
ROUNDINGS_PER_STEP = 6
#: total_air_kg adds four accounts: three roundings, once before and once after.
ROUNDINGS_PER_TOTAL = 3


def conservation_rel_tol(steps: int) -> float:
    """Worst-case relative drift of ``total_air_kg`` after ``steps`` integration steps:
    (ROUNDINGS_PER_STEP·steps + 2·ROUNDINGS_PER_TOTAL)·u. A leak of one 1 ms step's fill
    (~5e-6 kg of ~2.8 kg, 2e-6) is millions of times larger than this for any run here."""
    return (ROUNDINGS_PER_STEP * steps + 2 * ROUNDINGS_PER_TOTAL) * UNIT_ROUNDOFF


def integration_steps(model: PlantModel, durations_s) -> int:
    """An upper bound on the steps ``model.step`` takes for these intervals: a closed form is
    one step, else ``ceil(dt / max_step_s)`` substeps."""
    h = model.profile.integration.max_step_s
    return sum(max(1, math.ceil(dt / h)) for dt in durations_s if dt > 0.0)


def with_fields(profile, **sections):
    """A copy of ``profile`` with some fields of its sections replaced."""
    return dataclasses.replace(
        profile,
        **{
            name: dataclasses.replace(getattr(profile, name), **values)
            for name, values in sections.items()
        },
    )


def test_hand_figures_of_the_notes():
    assert pytest.approx(1.626, abs=0.001) == P_20FT / 1e5
    volume = lbf_to_n(30.0) / (RHO * 9.80665)
    assert volume * 1000 == pytest.approx(13.3, abs=0.05)
    assert gas.gas_mass_kg(volume, P_20FT, T_K) * 1000 == pytest.approx(25.7, abs=0.05)
    per_gram = n_to_lbf(gas.buoyancy_per_air_mass_n_per_kg(P_20FT, T_K, RHO)) / 1000
    assert per_gram == pytest.approx(1.17, abs=0.005)
    # An AL80 holds about 2.74 kg of air: about 107 full 30 lbf fills at 20 ft.
    cylinder = gas.gas_mass_kg(0.0111, 207e5, T_K)
    assert cylinder == pytest.approx(2.74, abs=0.02)
    assert cylinder / gas.gas_mass_kg(volume, P_20FT, T_K) == pytest.approx(107, abs=2)


def test_choked_flow_coefficient_is_the_textbook_0_0404():
    assert pytest.approx(0.0404, abs=0.0001) == gas.CHOKED_FLOW_COEFFICIENT
    assert pytest.approx(0.528, abs=0.001) == gas.CRITICAL_PRESSURE_RATIO


def test_default_rates_are_six_lbf_per_second_at_20_ft():
    model = PlantModel(load_plant_profile("paper"))
    assert model.fill_mass_flow_kg_per_s * 1000 == pytest.approx(5.1, abs=0.05)
    start = model.initial_state()
    after = model.step(start, True, False, 1.0)
    drop = n_to_lbf(model.observe(start).reaction_force_n - model.observe(after).reaction_force_n)
    # The rates are defined at 20 ft, where the vehicle starts: 6.0 up to the roundings of two
    # ~60 lbf forces and their difference (~1e-14 of 6 lbf); 1e-9 still catches any slip of
    # units or depth (>= 1e-3).
    assert drop == pytest.approx(6.0, rel=1e-9)


def _closed_form_reaction_lbf(model, fill_s, vent_s, start):
    """Paper eqs. 2–7 solved by hand: constant flows at constant depth."""
    mass = (
        start.chamber_air_kg
        + model.fill_mass_flow_kg_per_s * fill_s
        - model.vent_mass_flow_kg_per_s * vent_s
    )
    buoyancy = RHO * 9.80665 * gas.gas_volume_m3(mass, P_20FT, T_K)
    return n_to_lbf(model.wet_weight_n - buoyancy)


def test_closed_form_after_315_s_of_switching():
    model = PlantModel(load_plant_profile("paper"))
    rng = np.random.default_rng(7)
    state = model.initial_state()
    start = state
    fill_s = vent_s = 0.0
    # Commands at irregular times (not on the sample grid), as a controller's replies arrive.
    times = np.sort(rng.uniform(0.0, 315.0, 600))
    times = np.append(times, 315.0)
    t = 0.0
    valve = 0
    for t_next in times:
        dt = t_next - t
        fill, vent = valve == 1, valve == 2
        # Keep the chamber between empty and full so the closed form holds.
        force = n_to_lbf(model.observe(state).reaction_force_n)
        if force < 20:
            fill, vent = False, True
        elif force > 40:
            fill, vent = True, False
        state = model.step(state, fill, vent, dt)
        fill_s += dt * fill
        vent_s += dt * vent
        t = t_next
        valve = int(rng.integers(0, 3))
    assert state.t_s == pytest.approx(315.0)
    assert fill_s > 30 and vent_s > 30
    expected = _closed_form_reaction_lbf(model, fill_s, vent_s, start)
    assert n_to_lbf(model.observe(state).reaction_force_n) == pytest.approx(expected, abs=0.01)


def test_substepped_depth_change_matches_closed_form():
    # Constant mass flows do not care about depth, so after a dive the closed form is
    # m(t) = m0 + C_f·t and F_B = ρ·g·m·R·T / P(depth at the end). This exercises the 1 ms path.
    descent = Disturbances(depth_profile_m=((0.0, 6.096), (20.0, 12.0)))
    model = PlantModel(load_plant_profile("paper"), descent)
    start = model.initial_state()
    state = start
    for _ in range(50):
        state = model.step(state, True, False, 0.1)
    assert state.t_s == pytest.approx(5.0, abs=1e-9)  # 50 sums of 0.1 s: ~50·u·5 s, 3e-14
    mass = start.chamber_air_kg + model.fill_mass_flow_kg_per_s * 5.0
    pressure = gas.ambient_pressure_pa(6.096 + (12.0 - 6.096) * 0.25, RHO)
    expected = n_to_lbf(model.wet_weight_n - RHO * 9.80665 * gas.gas_volume_m3(mass, pressure, T_K))
    assert n_to_lbf(model.observe(state).reaction_force_n) == pytest.approx(expected, abs=0.01)


def test_boyle_law_on_a_depth_change():
    dive = Disturbances(depth_profile_m=((0.0, 6.096), (30.0, 20.0)))
    model = PlantModel(load_plant_profile("paper"), dive)
    state = model.initial_state()
    before = model.observe(state)
    for _ in range(300):
        state = model.step(state, False, False, 0.1)
    after = model.observe(state)
    assert after.depth_m == pytest.approx(20.0)
    # P·V is constant for the same air at the same temperature: with no valve open the mass is
    # untouched, and each side is fl(fl(fl(m·R)·T)/P)·P, four roundings.
    assert after.chamber_volume_m3 * after.ambient_pressure_pa == pytest.approx(
        before.chamber_volume_m3 * before.ambient_pressure_pa, rel=2 * 4 * UNIT_ROUNDOFF
    )
    assert after.chamber_volume_m3 < before.chamber_volume_m3
    assert after.reaction_force_n > before.reaction_force_n  # compressed air lifts less


def test_ascent_expands_the_air_and_spills_what_does_not_fit():
    profile = with_fields(load_plant_profile("paper"), chamber={"initial_volume_l": 29.0},
                          vehicle={"wet_weight_lbf": 80.0})
    model = PlantModel(profile, Disturbances(depth_profile_m=((0.0, 6.096), (10.0, 1.0))))
    state = model.initial_state()
    total = state.total_air_kg
    for _ in range(100):
        state = model.step(state, False, False, 0.1)
    out = model.observe(state)
    # V = m·R·T/P of the mass just capped to P·V_max/(R·T): a handful of roundings, far inside.
    assert out.chamber_volume_m3 == pytest.approx(0.030, rel=1e-9)
    assert state.spilled_air_kg > 0
    steps = integration_steps(model, [0.1] * 100)  # the depth changes: 1 ms substeps
    assert state.total_air_kg == pytest.approx(total, rel=conservation_rel_tol(steps))


def test_lift_off_is_reported_not_a_negative_force():
    model = PlantModel(load_plant_profile("paper"))
    state = model.initial_state()
    for _ in range(200):  # 20 s of fill: far past the 60 lbf wet weight
        state = model.step(state, True, False, 0.1)
    out = model.observe(state)
    assert out.off_bottom
    assert out.reaction_force_n == 0.0
    assert out.buoyancy_n > out.wet_weight_n
    assert out.chamber_volume_m3 == pytest.approx(0.030)  # full: the rest spilled
    assert state.spilled_air_kg > 0


def test_vent_cannot_go_below_empty():
    model = PlantModel(load_plant_profile("paper"))
    state = model.step(model.initial_state(), False, True, 60.0)
    assert state.chamber_air_kg == 0.0
    assert n_to_lbf(model.observe(state).reaction_force_n) == pytest.approx(60.0)


def test_payload_change_adds_to_the_reaction_force():
    model = PlantModel(
        load_plant_profile("paper"), Disturbances(payload_changes_lbf=((5.0, 8.0), (9.0, -3.0)))
    )
    state = model.initial_state()
    base = n_to_lbf(model.observe(state).reaction_force_n)
    forces = []
    for _ in range(100):
        state = model.step(state, False, False, 0.1)
        forces.append(n_to_lbf(model.observe(state).reaction_force_n))
    assert forces[30] == pytest.approx(base)
    assert forces[60] == pytest.approx(base + 8.0)
    assert forces[-1] == pytest.approx(base + 5.0)


def test_regulated_fill_holds_its_rate_then_falls_with_the_cylinder():
    profile = with_fields(
        load_plant_profile("field"),
        cylinder={"initial_pressure_bar": 12.0, "water_volume_l": 1.0},
        chamber={"initial_volume_l": 0.0, "volume_max_l": 1000.0},
        vehicle={"wet_weight_lbf": 5000.0},
    )
    model = PlantModel(profile)
    state = model.initial_state()
    rates = []
    for _ in range(40):
        before = state.chamber_air_kg
        state = model.step(state, True, False, 0.1)
        rates.append((state.chamber_air_kg - before) / 0.1)
    # A 0.5 g step out of ~25 g of air: the difference loses ~50u (~6e-15) to cancellation.
    assert rates[0] == pytest.approx(model.fill_mass_flow_kg_per_s, rel=1e-9)
    assert rates[-1] < 0.5 * rates[0]  # the regulator ran out of pressure
    assert all(b <= a + 1e-15 for a, b in itertools.pairwise(rates))


def test_unregulated_cylinder_drains_exponentially_while_choked():
    profile = with_fields(load_plant_profile("paper"), fill={"model": "cylinder"},
                          chamber={"volume_max_l": 5000.0}, vehicle={"wet_weight_lbf": 1e5})
    model = PlantModel(profile)
    state = model.initial_state()
    m0 = state.cylinder_air_kg
    for _ in range(100):
        state = model.step(state, True, False, 0.1)
    decay = (gas.CHOKED_FLOW_COEFFICIENT * model.fill_area_m2 * gas.R_AIR_J_PER_KG_K
             * math.sqrt(T_K) / model.cylinder_m3)
    # 100 closed-form steps, each m·exp(-k·dt): the argument's rounding (k·dt·u, k·dt < 1), exp
    # (within 1 ulp, 2u) and the product; cylinder - (cylinder - end) is exact (Sterbenz).
    # The reference m0·exp(-k·10) adds the same, once.
    per_step = 1 + 2 + 1
    assert state.cylinder_air_kg == pytest.approx(
        m0 * math.exp(-decay * 10.0), rel=(100 + 1) * per_step * UNIT_ROUNDOFF + 10 * decay
        * UNIT_ROUNDOFF)


def test_gas_head_vent_matches_its_closed_form():
    model = PlantModel(load_plant_profile("field"))
    state = model.initial_state()
    m0 = state.chamber_air_kg
    state = model.step(state, False, True, 1.5)
    root = math.sqrt(m0) - 0.5 * model.vent_head_k * 1.5
    # The model computes the same root bit for bit; then vented = m0 - root², chamber =
    # m0 - vented: two roundings of at most u·m0 each.
    assert state.chamber_air_kg == pytest.approx(root * root, abs=2 * UNIT_ROUNDOFF * m0)
    # At the reference volume the rate is the profile's 6 lbf/s.
    ref = gas.gas_mass_kg(0.0133, P_20FT, T_K)
    assert model.vent_head_k * math.sqrt(ref) == pytest.approx(model.vent_mass_flow_kg_per_s)


valve_sequences = st.lists(
    st.tuples(st.booleans(), st.booleans(), st.floats(0.0, 3.0)), min_size=1, max_size=40
)


@pytest.mark.parametrize("name", ["paper", "field"])
@settings(max_examples=40, deadline=None)
@given(sequence=valve_sequences)
def test_air_is_conserved(name, sequence):
    model = PlantModel(
        load_plant_profile(name),
        Disturbances(depth_profile_m=((0.0, 6.0), (20.0, 2.0), (40.0, 9.0))),
    )
    state = model.initial_state()
    total = state.total_air_kg
    for fill, vent, dt in sequence:
        state = model.step(state, fill, vent, dt)
        assert state.chamber_air_kg >= 0.0
        assert state.cylinder_air_kg >= 0.0
    # Not a fixed 1e-12: 40 intervals of up to 3 s in 1 ms substeps are up to 120 000 steps,
    # whose roundings may add up to 8e-11 (a counterexample drifted 2.8e-12 in a fresh clone).
    steps = integration_steps(model, [dt for _, _, dt in sequence])
    assert state.total_air_kg == pytest.approx(total, rel=conservation_rel_tol(steps))
