"""The ballast plant (paper eqs. 2–7 and the paper's "future work"), as pure functions.

``PlantModel.step(state, fill, vent, dt_s) -> state`` advances the air masses; ``observe(state)``
gives the forces. Valve states only change at command times, so each interval between commands is
integrated in closed form where one exists (constant flows, a choked orifice on a regulated or
draining cylinder, a gas-head vent, all at constant depth) and otherwise with steps of at most
``integration.max_step_s`` (1 ms): while the depth changes, while fill and vent are open together,
or across a change of flow regime.

Mass is conserved by construction: every kilogram that leaves the cylinder enters the chamber, and
every kilogram that leaves the chamber is counted as vented (through the valve) or spilled (out of
the open bottom when the chamber overfills or its air expands on ascent).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

from hil.plant import gas
from hil.plant.disturbances import Disturbances
from hil.plant.profile import PlantProfile
from hil.units import celsius_to_kelvin, lbf_to_n


class PlantState(NamedTuple):
    """The plant's state: where all the air is, at time ``t_s``.

    A named tuple rather than a frozen dataclass: it is built once per step in the real-time
    loop, and a tuple is several times cheaper to build.
    """

    t_s: float
    chamber_air_kg: float
    cylinder_air_kg: float
    vented_air_kg: float = 0.0
    spilled_air_kg: float = 0.0

    @property
    def total_air_kg(self) -> float:
        """Cylinder + chamber + vented + spilled: constant over a run."""
        return self.cylinder_air_kg + self.chamber_air_kg + self.vented_air_kg + (
            self.spilled_air_kg
        )


class PlantOutputs(NamedTuple):
    """What the plant looks like from outside at one instant (SI)."""

    t_s: float
    depth_m: float
    ambient_pressure_pa: float
    chamber_volume_m3: float
    buoyancy_n: float
    wet_weight_n: float
    reaction_force_n: float
    off_bottom: bool
    cylinder_pressure_pa: float


@dataclass(frozen=True)
class PlantModel:
    """A plant profile compiled into the constants its equations need.

    Args:
        profile: the simulated hardware.
        disturbances: depth profile and payload changes over time.
    """

    profile: PlantProfile
    disturbances: Disturbances = field(default_factory=Disturbances)
    # Derived in __post_init__ from the profile; never passed in.
    temperature_k: float = field(init=False, repr=False)
    water_density: float = field(init=False, repr=False)
    chamber_max_m3: float = field(init=False, repr=False)
    cylinder_m3: float = field(init=False, repr=False)
    wet_weight_n: float = field(init=False, repr=False)
    regulator_pa: float = field(init=False, repr=False)
    fill_mass_flow_kg_per_s: float = field(init=False, repr=False)
    fill_area_m2: float = field(init=False, repr=False)
    vent_mass_flow_kg_per_s: float = field(init=False, repr=False)
    vent_head_k: float = field(init=False, repr=False)
    fixed_ambient_pa: float = field(init=False, repr=False)

    def __post_init__(self) -> None:
        p = self.profile
        t_k = celsius_to_kelvin(p.environment.air_temperature_c)
        rho = p.environment.seawater_density_kg_per_m3
        set_ = object.__setattr__  # frozen: derived constants are fixed at construction
        set_(self, "temperature_k", t_k)
        set_(self, "water_density", rho)
        set_(self, "chamber_max_m3", p.chamber.volume_max_l / 1000.0)
        set_(self, "cylinder_m3", p.cylinder.water_volume_l / 1000.0)
        set_(self, "wet_weight_n", lbf_to_n(p.vehicle.wet_weight_lbf))
        set_(self, "regulator_pa", p.fill.regulator_pressure_bar * 1e5)
        set_(self, "fixed_ambient_pa", gas.ambient_pressure_pa(p.environment.depth_m, rho))

        # The paper's rates are buoyancy rates measured at one depth: turn them into air flows.
        fill_ref_pa = gas.ambient_pressure_pa(p.fill.reference_depth_m, rho)
        fill_ref_kg_s = lbf_to_n(p.fill.rate_lbf_per_s) / gas.buoyancy_per_air_mass_n_per_kg(
            fill_ref_pa, t_k, rho
        )
        set_(self, "fill_mass_flow_kg_per_s", fill_ref_kg_s)
        upstream_ref_pa = (
            fill_ref_pa + self.regulator_pa
            if p.fill.model == "regulated"
            else p.cylinder.initial_pressure_bar * 1e5
        )
        unit_flow = gas.orifice_mass_flow_kg_per_s(1.0, upstream_ref_pa, fill_ref_pa, t_k)
        set_(self, "fill_area_m2", fill_ref_kg_s / unit_flow if unit_flow > 0 else 0.0)

        vent_ref_pa = gas.ambient_pressure_pa(p.vent.reference_depth_m, rho)
        vent_ref_kg_s = lbf_to_n(p.vent.rate_lbf_per_s) / gas.buoyancy_per_air_mass_n_per_kg(
            vent_ref_pa, t_k, rho
        )
        set_(self, "vent_mass_flow_kg_per_s", vent_ref_kg_s)
        # Gas-head vent: ṁ ∝ √(ρ_gas·h) ∝ √(P·V) = √(m·R·T), so ṁ = k·√m at any depth.
        ref_mass = gas.gas_mass_kg(p.vent.reference_volume_l / 1000.0, vent_ref_pa, t_k)
        set_(self, "vent_head_k", vent_ref_kg_s / math.sqrt(ref_mass))

    # -- state ---------------------------------------------------------------------------------

    def ambient_pa(self, t_s: float) -> float:
        """Ambient pressure at the chamber at ``t_s``."""
        if not self.disturbances.has_depth_profile:
            return self.fixed_ambient_pa
        depth = self.disturbances.depth_m(t_s, self.profile.environment.depth_m)
        return gas.ambient_pressure_pa(depth, self.water_density)

    def initial_state(self) -> PlantState:
        """The plant at t = 0: the profile's initial chamber volume and a full cylinder."""
        p = self.profile
        chamber = gas.gas_mass_kg(
            p.chamber.initial_volume_l / 1000.0, self.ambient_pa(0.0), self.temperature_k
        )
        cylinder = gas.gas_mass_kg(
            self.cylinder_m3, p.cylinder.initial_pressure_bar * 1e5, self.temperature_k
        )
        return self._spill(PlantState(0.0, chamber, cylinder), self.ambient_pa(0.0))

    def observe(self, state: PlantState) -> PlantOutputs:
        """Forces and volumes of ``state`` (paper eq. 2: F_R = F_W − F_B, never below zero)."""
        t = state.t_s
        disturbances = self.disturbances
        depth = disturbances.depth_m(t, self.profile.environment.depth_m)
        pressure = self.ambient_pa(t)
        volume = gas.gas_volume_m3(state.chamber_air_kg, pressure, self.temperature_k)
        buoyancy = gas.buoyancy_n(volume, self.water_density)
        weight = self.wet_weight_n
        if disturbances.payload_changes_lbf:
            weight += lbf_to_n(disturbances.payload_lbf(t))
        net = weight - buoyancy
        # Positional: this runs once per sample in the real-time loop.
        return PlantOutputs(
            t, depth, pressure, volume, buoyancy, weight, max(net, 0.0), net < 0.0,
            self._cylinder_pa(state.cylinder_air_kg),
        )

    # -- integration ---------------------------------------------------------------------------

    def effective_valves(self, t_s: float, fill: bool, vent: bool) -> tuple[float, float]:
        """The valves' effective openings at ``t_s`` for the commanded ``fill`` and ``vent``
        (flow as a fraction of a healthy open valve's): a healthy plant does what it is told.
        :class:`hil.faults.plant.FaultyPlant` answers otherwise."""
        return (1.0 if fill else 0.0), (1.0 if vent else 0.0)

    def step(self, state: PlantState, fill: float, vent: float, dt_s: float) -> PlantState:
        """Advance ``state`` by ``dt_s`` with the fill and vent valves held as given: True or
        1 is a healthy open valve, a fraction a valve that passes that part of its flow (a
        leak, a failed regulator; :mod:`hil.faults.plant`)."""
        if dt_s <= 0.0:
            return state
        t0, t1 = state.t_s, state.t_s + dt_s
        if self.disturbances.depth_constant(t0, t1) and not (fill and vent):
            pressure = self.ambient_pa(t0)
            exact = self._advance(state, fill, vent, dt_s, pressure, exact_only=True)
            if exact is not None:
                return self._spill(exact, pressure)
        count = max(1, math.ceil(dt_s / self.profile.integration.max_step_s - 1e-9))
        h = dt_s / count
        for i in range(count):
            mid = t0 + (i + 0.5) * h
            state = self._advance(state, fill, vent, h, self.ambient_pa(mid), exact_only=False)
            # Pin the clock to the grid so that many substeps do not drift.
            state = state._replace(t_s=t0 + (i + 1) * h if i + 1 < count else t1)
            state = self._spill(state, self.ambient_pa(state.t_s))
        return state

    def _advance(
        self,
        state: PlantState,
        fill: float,
        vent: float,
        dt_s: float,
        pressure_pa: float,
        *,
        exact_only: bool,
    ) -> PlantState | None:
        filled = 0.0
        if fill:
            # A valve passing a fraction of its flow moves in dt what an open one moves in
            # fraction·dt: exact for every closed form here (each is a function of flow·time).
            filled_or_none = self._fill_mass(state.cylinder_air_kg, dt_s * fill, pressure_pa,
                                             exact_only)
            if filled_or_none is None:
                return None
            filled = filled_or_none
        vented = 0.0
        if vent:
            # With both valves open (an interlock violation) the vent sees the fill half-way in.
            vented = min(
                self._vent_mass(state.chamber_air_kg + 0.5 * filled, dt_s * vent),
                state.chamber_air_kg + filled,
            )
        return PlantState(
            t_s=state.t_s + dt_s,
            chamber_air_kg=state.chamber_air_kg + filled - vented,
            cylinder_air_kg=state.cylinder_air_kg - filled,
            vented_air_kg=state.vented_air_kg + vented,
            spilled_air_kg=state.spilled_air_kg,
        )

    def _cylinder_pa(self, cylinder_kg: float) -> float:
        return cylinder_kg * gas.R_AIR_J_PER_KG_K * self.temperature_k / self.cylinder_m3

    def _cylinder_kg_at(self, pressure_pa: float) -> float:
        return gas.gas_mass_kg(self.cylinder_m3, pressure_pa, self.temperature_k)

    def _fill_mass(
        self, cylinder_kg: float, dt_s: float, pressure_pa: float, exact_only: bool
    ) -> float | None:
        """Air moved from the cylinder into the chamber in ``dt_s``, or None where
        ``exact_only`` and no closed form covers the interval."""
        available = cylinder_kg - self._cylinder_kg_at(pressure_pa)
        if available <= 0.0:
            return 0.0
        model = self.profile.fill.model
        if model == "constant":
            return min(self.fill_mass_flow_kg_per_s * dt_s, available)
        t_k = self.temperature_k
        if model == "regulated":
            upstream = pressure_pa + self.regulator_pa
            threshold = self._cylinder_kg_at(upstream)
            if cylinder_kg >= threshold:
                rate = gas.orifice_mass_flow_kg_per_s(self.fill_area_m2, upstream, pressure_pa, t_k)
                moved = rate * dt_s
                if cylinder_kg - moved >= threshold:
                    return moved
                if exact_only:
                    return None
                return self._fill_midpoint(cylinder_kg, dt_s, pressure_pa, available)
        # Straight from the cylinder: choked flow ∝ P_cyl ∝ m_cyl, so m_cyl decays exponentially.
        choke_kg = self._cylinder_kg_at(pressure_pa / gas.CRITICAL_PRESSURE_RATIO)
        if cylinder_kg >= choke_kg:
            decay = (
                gas.CHOKED_FLOW_COEFFICIENT
                * self.fill_area_m2
                * gas.R_AIR_J_PER_KG_K
                * math.sqrt(t_k)
                / self.cylinder_m3
            )
            end_kg = cylinder_kg * math.exp(-decay * dt_s)
            if end_kg >= choke_kg:
                return cylinder_kg - end_kg
        if exact_only:
            return None
        return self._fill_midpoint(cylinder_kg, dt_s, pressure_pa, available)

    def _fill_rate(self, cylinder_kg: float, pressure_pa: float) -> float:
        upstream = self._cylinder_pa(cylinder_kg)
        if self.profile.fill.model == "regulated":
            upstream = min(upstream, pressure_pa + self.regulator_pa)
        return gas.orifice_mass_flow_kg_per_s(
            self.fill_area_m2, upstream, pressure_pa, self.temperature_k
        )

    def _fill_midpoint(
        self, cylinder_kg: float, dt_s: float, pressure_pa: float, available: float
    ) -> float:
        first = self._fill_rate(cylinder_kg, pressure_pa)
        mid = self._fill_rate(cylinder_kg - 0.5 * first * dt_s, pressure_pa)
        return min(max(mid * dt_s, 0.0), available)

    def _vent_mass(self, chamber_kg: float, dt_s: float) -> float:
        """Air vented from the chamber in ``dt_s`` (closed form for both vent models)."""
        if chamber_kg <= 0.0:
            return 0.0
        if self.profile.vent.model == "constant":
            return min(self.vent_mass_flow_kg_per_s * dt_s, chamber_kg)
        # ṁ = k·√m  ⇒  √m falls linearly at k/2 until the chamber is empty.
        root = math.sqrt(chamber_kg) - 0.5 * self.vent_head_k * dt_s
        return chamber_kg - (root * root if root > 0.0 else 0.0)

    def _spill(self, state: PlantState, pressure_pa: float) -> PlantState:
        cap = gas.gas_mass_kg(self.chamber_max_m3, pressure_pa, self.temperature_k)
        if state.chamber_air_kg <= cap:
            return state
        return state._replace(
            chamber_air_kg=cap,
            spilled_air_kg=state.spilled_air_kg + state.chamber_air_kg - cap,
        )
