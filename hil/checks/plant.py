"""The plant's own state: the vehicle must stay on the seabed (``plant.*``)."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from hil.checks.measurement import Limit, Measurement
from hil.checks.record import RunRecord
from hil.checks.specs import SPECS
from hil.checks.timing import first_time

_OFF_BOTTOM = SPECS["plant.off_bottom_s"]


def measure(record: RunRecord, lim: Mapping[str, Limit]) -> list[Measurement]:
    """``plant.off_bottom_s`` of ``record``: how long the vehicle was lifted off, from when."""
    off_s = float(np.count_nonzero(record.off_bottom)) * record.sample_period_s
    return [_OFF_BOTTOM.judge(off_s, lim, at_s=first_time(record, record.off_bottom),
                              detail="the vehicle lifted off the seabed" if off_s else "")]
