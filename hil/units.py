"""The one place where user-facing units meet SI.

Physics inside the bench is SI (newtons, kilograms, pascals, metres, kelvin). The domain speaks
pounds-force, so every force that crosses a user-facing edge (config files, CAN frames, reports,
the dashboard) is converted here and nowhere else.
"""

from __future__ import annotations

#: Standard gravity, m/s² (exact by definition).
G_STANDARD_M_PER_S2 = 9.80665
#: One pound-force in newtons (exact: 0.45359237 kg × g_n).
NEWTONS_PER_LBF = 0.45359237 * G_STANDARD_M_PER_S2
#: One foot in metres (exact).
METRES_PER_FOOT = 0.3048
#: Standard atmosphere at sea level, Pa.
P_ATM_PA = 101_325.0


def lbf_to_n(force_lbf: float) -> float:
    """Pounds-force to newtons."""
    return force_lbf * NEWTONS_PER_LBF


def n_to_lbf(force_n: float) -> float:
    """Newtons to pounds-force."""
    return force_n / NEWTONS_PER_LBF


def ft_to_m(length_ft: float) -> float:
    """Feet to metres."""
    return length_ft * METRES_PER_FOOT


def celsius_to_kelvin(temperature_c: float) -> float:
    """Degrees Celsius to kelvin."""
    return temperature_c + 273.15
