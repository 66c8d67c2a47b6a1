"""What the bench rejected on the bus, for information (``bus.rejected_frames``)."""

from __future__ import annotations

from collections.abc import Mapping

from hil.checks.measurement import Measurement
from hil.checks.specs import SPECS

_REJECTED = SPECS["bus.rejected_frames"]


def measure(rejected: Mapping[str, int]) -> list[Measurement]:
    """``bus.rejected_frames``: the frames rejected, by kind (malformed, unknown, error)."""
    return [_REJECTED.judge(sum(rejected.values()),
                            detail=", ".join(f"{k}: {v}" for k, v in sorted(rejected.items())))]
