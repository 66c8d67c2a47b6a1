"""What the world does to the plant over time: seafloor depth and payload changes.

Scenarios supply these; the plant only reads them. Both are plain, validated data with pure
look-ups, so the plant's step stays a pure function of (state, valves, dt).
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass

from hil.config import spec
from hil.errors import ConfigError

#: Plausible bounds, generous but finite: a week of mission, the Challenger Deep, and a payload
#: change as large as the largest wet weight a plant profile accepts.
MAX_TIME_S = 7 * 24 * 3600.0
MAX_DEPTH_M = 11_000.0
MAX_PAYLOAD_LBF = 10_000.0


@dataclass(frozen=True)
class Disturbances:
    """Seafloor depth over time and step changes of the vehicle's wet weight.

    Attributes:
        depth_profile_m: ``(t_s, depth_m)`` breakpoints, linear in between and held after the
            last; empty keeps the plant profile's depth. Times must increase.
        payload_changes_lbf: ``(t_s, delta_wet_weight_lbf)`` steps: a sample taken aboard adds
            weight (positive), a dropped weight removes it (negative).
    """

    depth_profile_m: tuple[tuple[float, float], ...] = spec(())
    payload_changes_lbf: tuple[tuple[float, float], ...] = spec(())

    def validate(self) -> None:
        times = [t for t, _ in self.depth_profile_m]
        for i, (t_s, depth_m) in enumerate(self.depth_profile_m):
            if not (0.0 <= t_s <= MAX_TIME_S and 0.0 <= depth_m <= MAX_DEPTH_M):
                raise ConfigError(
                    f"got ({t_s:g}, {depth_m:g}); expected 0 <= t_s <= {MAX_TIME_S:g} and "
                    f"0 <= depth_m <= {MAX_DEPTH_M:g} (the deepest ocean)",
                    field=f"depth_profile_m[{i}]",
                )
            if i and t_s <= times[i - 1]:
                raise ConfigError(
                    f"time {t_s:g} s does not come after {times[i - 1]:g} s; expected "
                    "increasing times",
                    field=f"depth_profile_m[{i}]",
                )
        for i, (t_s, delta_lbf) in enumerate(self.payload_changes_lbf):
            if not (0.0 <= t_s <= MAX_TIME_S and abs(delta_lbf) <= MAX_PAYLOAD_LBF):
                raise ConfigError(
                    f"got ({t_s:g}, {delta_lbf:g}); expected 0 <= t_s <= {MAX_TIME_S:g} and "
                    f"-{MAX_PAYLOAD_LBF:g} <= delta_wet_weight_lbf <= {MAX_PAYLOAD_LBF:g}",
                    field=f"payload_changes_lbf[{i}]")

    @property
    def has_depth_profile(self) -> bool:
        return bool(self.depth_profile_m)

    def depth_m(self, t_s: float, default_m: float) -> float:
        """Depth at ``t_s``: linear between breakpoints, held before the first and after the
        last."""
        points = self.depth_profile_m
        if not points:
            return default_m
        if t_s <= points[0][0]:
            return points[0][1]
        if t_s >= points[-1][0]:
            return points[-1][1]
        i = bisect.bisect_right([p[0] for p in points], t_s)
        (t0, d0), (t1, d1) = points[i - 1], points[i]
        return d0 + (d1 - d0) * (t_s - t0) / (t1 - t0)

    def depth_constant(self, t0_s: float, t1_s: float) -> bool:
        """Whether the depth stays the same over ``[t0_s, t1_s]``."""
        points = self.depth_profile_m
        if len(points) < 2 or t1_s <= points[0][0] or t0_s >= points[-1][0]:
            return True
        inside = [d for t, d in points if t0_s < t < t1_s]
        ends = (self.depth_m(t0_s, 0.0), self.depth_m(t1_s, 0.0))
        return all(d == ends[0] for d in (*inside, ends[1]))

    def payload_lbf(self, t_s: float) -> float:
        """The sum of payload changes that have happened by ``t_s``."""
        return sum(delta for t, delta in self.payload_changes_lbf if t <= t_s)
