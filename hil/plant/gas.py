"""Gas and hydrostatics: the pure formulas the plant is made of (SI throughout)."""

from __future__ import annotations

import math

from hil.units import G_STANDARD_M_PER_S2, P_ATM_PA

#: Specific gas constant of dry air, J/(kg·K).
R_AIR_J_PER_KG_K = 287.05
#: Ratio of specific heats of air.
GAMMA_AIR = 1.4
#: Below this downstream/upstream pressure ratio an orifice is choked.
CRITICAL_PRESSURE_RATIO = (2.0 / (GAMMA_AIR + 1.0)) ** (GAMMA_AIR / (GAMMA_AIR - 1.0))
#: ṁ = CHOKED_FLOW_COEFFICIENT · Cd·A · P1 / √T1 for choked air flow (≈ 0.0404, SI).
CHOKED_FLOW_COEFFICIENT = math.sqrt(GAMMA_AIR / R_AIR_J_PER_KG_K) * (
    2.0 / (GAMMA_AIR + 1.0)
) ** ((GAMMA_AIR + 1.0) / (2.0 * (GAMMA_AIR - 1.0)))


def ambient_pressure_pa(depth_m: float, water_density_kg_per_m3: float) -> float:
    """Absolute pressure at ``depth_m`` below the surface."""
    return P_ATM_PA + water_density_kg_per_m3 * G_STANDARD_M_PER_S2 * depth_m


def gas_volume_m3(mass_kg: float, pressure_pa: float, temperature_k: float) -> float:
    """Isothermal ideal gas (paper eq. 4): V = m·R_s·T / P."""
    return mass_kg * R_AIR_J_PER_KG_K * temperature_k / pressure_pa


def gas_mass_kg(volume_m3: float, pressure_pa: float, temperature_k: float) -> float:
    """Inverse of :func:`gas_volume_m3`."""
    return pressure_pa * volume_m3 / (R_AIR_J_PER_KG_K * temperature_k)


def buoyancy_n(volume_m3: float, water_density_kg_per_m3: float) -> float:
    """Weight of the water the chamber's air displaces: F_B = ρ·g·V."""
    return water_density_kg_per_m3 * G_STANDARD_M_PER_S2 * volume_m3


def buoyancy_per_air_mass_n_per_kg(
    pressure_pa: float, temperature_k: float, water_density_kg_per_m3: float
) -> float:
    """∂F_B/∂m = ρ·g·R_s·T / P: the buoyancy one kilogram of air buys at this pressure."""
    return water_density_kg_per_m3 * G_STANDARD_M_PER_S2 * R_AIR_J_PER_KG_K * temperature_k / (
        pressure_pa
    )


def orifice_mass_flow_kg_per_s(
    effective_area_m2: float, upstream_pa: float, downstream_pa: float, temperature_k: float
) -> float:
    """Compressible flow of air through an orifice of effective area Cd·A.

    Choked while downstream/upstream ≤ 0.528 (ṁ ∝ P1, the notes' 0.0404·Cd·A·P1/√T1),
    subsonic above it, zero when the pressure does not push forward.
    """
    if upstream_pa <= downstream_pa or effective_area_m2 <= 0.0:
        return 0.0
    ratio = downstream_pa / upstream_pa
    if ratio <= CRITICAL_PRESSURE_RATIO:
        return CHOKED_FLOW_COEFFICIENT * effective_area_m2 * upstream_pa / math.sqrt(temperature_k)
    g = GAMMA_AIR
    term = ratio ** (2.0 / g) - ratio ** ((g + 1.0) / g)
    return (
        effective_area_m2
        * upstream_pa
        * math.sqrt(2.0 * g / ((g - 1.0) * R_AIR_J_PER_KG_K * temperature_k) * term)
    )
