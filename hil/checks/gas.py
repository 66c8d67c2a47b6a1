"""The air budget: waste against the ideal and what is left in the cylinder (``gas.*``)."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from hil.checks.measurement import Limit, Measurement
from hil.checks.record import RunRecord
from hil.checks.specs import SPECS

_WASTE = SPECS["gas.waste_ratio"]
_REMAINING = SPECS["gas.cylinder_remaining_fraction"]


def measure(record: RunRecord, lim: Mapping[str, Limit]) -> list[Measurement]:
    """The ``gas.*`` checks of ``record`` judged by the resolved limits ``lim``."""
    used_kg = record.initial_cylinder_air_kg - record.final_cylinder_air_kg
    # The ideal: just the air each step's new buoyancy needs, never venting any of it.
    required_lbf = record.wet_weight_lbf - record.setpoint_lbf
    change = np.flatnonzero(np.diff(required_lbf) != 0) + 1
    starts = np.concatenate(([0], change))
    need_kg = required_lbf[starts] * record.air_per_buoyancy_kg_per_lbf[starts]
    previous = np.concatenate(
        ([record.initial_buoyancy_lbf * record.air_per_buoyancy_kg_per_lbf[0]], need_kg[:-1])
    )
    ideal_kg = float(np.sum(np.maximum(need_kg - previous, 0.0)))
    floor_kg = float(record.air_per_buoyancy_kg_per_lbf[0])  # 1 lbf worth, against 0/0
    ratio = used_kg / max(ideal_kg, floor_kg)
    remaining = record.final_cylinder_air_kg / record.initial_cylinder_air_kg
    return [
        _WASTE.judge(ratio, lim, detail=f"{used_kg * 1e3:.1f} g of air used for an ideal "
                     f"{ideal_kg * 1e3:.1f} g", used_g=used_kg * 1e3, ideal_g=ideal_kg * 1e3),
        _REMAINING.judge(remaining, lim, detail="air left in the supply cylinder"),
    ]
