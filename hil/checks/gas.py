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
    # The ideal: just the air the buoyancy asked for needs, never venting any of it. The need
    # changes with the setpoint and the payload (the buoyancy asked for) and with the depth
    # (the air one lbf of it takes): a hold over a sloping seabed needs air too.
    need_kg = (record.wet_weight_lbf - record.setpoint_lbf) * record.air_per_buoyancy_kg_per_lbf
    start_kg = record.initial_buoyancy_lbf * record.air_per_buoyancy_kg_per_lbf[0]
    increments = np.diff(np.concatenate(([start_kg], need_kg)))
    ideal_kg = float(np.sum(np.maximum(increments, 0.0)))  # NaN from a bus: not judged
    floor_kg = float(record.air_per_buoyancy_kg_per_lbf[0])  # 1 lbf worth, against 0/0
    ratio = used_kg / max(ideal_kg, floor_kg)
    remaining = record.final_cylinder_air_kg / record.initial_cylinder_air_kg
    return [
        _WASTE.judge(ratio, lim, detail=f"{used_kg * 1e3:.1f} g of air used for an ideal "
                     f"{ideal_kg * 1e3:.1f} g", used_g=used_kg * 1e3, ideal_g=ideal_kg * 1e3),
        _REMAINING.judge(remaining, lim, detail="air left in the supply cylinder"),
    ]
