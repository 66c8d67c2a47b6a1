"""Every check declared once, as OpenHTF declares a measurement: name, unit, default limit, doc.

:data:`SPECS` is the one place a check's facts live. The default limits
(:data:`hil.checks.DEFAULT_LIMITS`, :func:`hil.checks.resolve_limits`), which checks a bystander
on the bus cannot judge (:func:`hil.observer.needs_plant`), the bound a view shows
(:func:`limit_bound`) and the table in ``docs/checks.md`` (checked by a test) all come from here;
the evaluators (one module per family) build each measurement from its spec, so a name, a unit
or a direction cannot differ between them. Names are written out whole so that grep finds them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

from hil.checks.measurement import Limit, Measurement, at_least, at_most, outcome_of

__all__ = ["RUN_DEADBAND", "SPECS", "CheckSpec", "FollowsDeadband", "limit_bound"]


@dataclass(frozen=True)
class FollowsDeadband:
    """A default limit whose bound is the run's own deadband (a wider band allows a larger
    error while holding); the direction is fixed, the bound known only once the run is."""

    op: str = "<="

    def at(self, deadband_lbf: float) -> Limit:
        """The limit for a run whose (widest) deadband is ``deadband_lbf``."""
        return Limit(self.op, float(deadband_lbf))

    def __str__(self) -> str:
        return f"{self.op} the deadband"


#: The default limit of at most the run's deadband.
RUN_DEADBAND = FollowsDeadband()

_NO_LIMITS: Mapping[str, Limit] = MappingProxyType({})


@dataclass(frozen=True)
class CheckSpec:
    """One check's declaration.

    Attributes:
        name: the full dotted name, ``family.figure_unit``.
        unit: the unit of its value (``lbf``, ``s``, ``ms``, ``us``, ``1/min``, ``count``,
            ``ratio``).
        default: its default limit: a :class:`Limit` (direction and bound), :data:`RUN_DEADBAND`,
            or None for a figure reported for information and judged by no limit.
        doc: one line on what it measures (the ``docs/checks.md`` table says the same).
        needs_plant: what only the plant knows that it is computed from (``"the true plant
            force"``), so that it cannot be judged from a bus alone; empty if it can.
    """

    name: str
    unit: str
    default: Limit | FollowsDeadband | None
    doc: str
    needs_plant: str = ""

    @property
    def family(self) -> str:
        """The name's first part: ``timing``, ``stability``, ``estimate``, ``valves``, ..."""
        return self.name.partition(".")[0]

    @property
    def informational(self) -> bool:
        """Reported with outcome INFO, never judged (no limit, none can be set)."""
        return self.default is None

    @property
    def op(self) -> str | None:
        """The default limit's direction (``<=``/``>=``), None if informational."""
        return None if self.default is None else self.default.op

    def judge(
        self,
        value: float,
        limits: Mapping[str, Limit] = _NO_LIMITS,
        *,
        at_s: float | None = None,
        detail: str = "",
        **extra: Any,
    ) -> Measurement:
        """The measurement of this check: ``value`` judged by ``limits[name]`` (the resolved
        limits of the run; not read for an informational check)."""
        limit = None if self.default is None else limits[self.name]
        # Built here rather than through Measurement.judge: one call less, 24 times a run.
        return Measurement(self.name, float(value), self.unit, limit, outcome_of(value, limit),
                           at_s, detail, extra)


_TRUE_FORCE = "the true plant force"
_CYLINDER_AIR = "the cylinder's air"


_SPECS: tuple[CheckSpec, ...] = (
    CheckSpec("timing.response_latency_p99_ms", "ms", at_most(50.0),
              "LoadCell sent → the ValveCmd echoing its counter received (wall clock, both "
              "clocks)"),
    CheckSpec("timing.missed_replies", "count", at_most(0),
              "LoadCell frames with no echoing ValveCmd before the next frame (real time) or the "
              "reply timeout (fast)"),
    CheckSpec("timing.counter_mismatches", "count", at_most(0),
              "ValveCmd frames echoing a counter the bench never sent or already gave up on"),
    CheckSpec("timing.heartbeat_period_max_s", "s", at_most(1.5),
              "longest gap without a ControllerStatus, counting from the start and to the end"),
    CheckSpec("timing.bench_schedule_error_p99_us", "us", at_most(1000.0),
              "the bench's own LoadCell send time against its deadline; 0 on the simulated "
              "clock"),
    CheckSpec("timing.missed_while_bench_late", "count", at_most(0),
              "LoadCell frames unanswered in a reply window the bench cut short (it sent the "
              "frame or the next one more than a tenth of a period late: a host stall); not "
              "counted in timing.missed_replies or the dead rule; any makes the run "
              "inconclusive"),
    CheckSpec("timing.loadcell_gap_max_s", "s", at_most(0.4),
              "the longest wall-clock time between two LoadCells the bench sent one after the "
              "other (a fault's silence excepted): what the controller's watchdog (0.5 s) "
              "times, so a host or bench stall; over the limit the run is inconclusive"),
    CheckSpec("controller.failures", "count", at_most(0),
              "a controller that died (process exit code or signal), stopped answering "
              "(its own misses in a row for 1 s, twice its watchdog, at any rate) or took its "
              "bus down, with when and how"),
    CheckSpec("controller.unprompted_watchdog_closes", "count", at_most(0),
              "watchdog closes (Mode WATCHDOG, or a close re-echoing an answered counter) with "
              "nothing to close for: no fault, no stretch without a valid LoadCell and no gap "
              "in the bench's LoadCells over timing.loadcell_gap_max_s's limit before it"),
    CheckSpec("stability.max_overshoot_lbf", "lbf", at_most(1.0),
              "how far beyond the band the true force went on the far side after first entering "
              "it", needs_plant=_TRUE_FORCE),
    CheckSpec("stability.max_settling_time_s", "s", at_most(15.0),
              "from the start of a hold until the true force is inside the band to stay, "
              "within what the load cell resolves",
              needs_plant=_TRUE_FORCE),
    CheckSpec("stability.min_time_in_band", "ratio", at_least(0.9),
              "fraction of each hold, after first entry, with the true force in the band",
              needs_plant=_TRUE_FORCE),
    CheckSpec("stability.rms_error_lbf", "lbf", RUN_DEADBAND,
              "RMS of true force − setpoint while holding (after first entry)",
              needs_plant=_TRUE_FORCE),
    CheckSpec("stability.limit_cycle_segments", "count", at_most(0),
              "holds that oscillate: ≥ 2 alternating-sign band exits, or 1 with ≥ 2 fill↔vent "
              "reversals a minute; the dominant frequency in 0.05–0.5 Hz is reported",
              needs_plant=_TRUE_FORCE),
    CheckSpec("record.longest_judged_hold_s", "s", at_least(15.0),
              "over the holds, the longest time from the force first out of the band (true "
              "force; measured from a bus log) to the hold's last sample: under the settling "
              "limit (or this bound, if lower) no hold could fail settling and the run is, "
              "unless another check failed, inconclusive"),
    # The same figures on the controller's own estimate: information, judged by no limit.
    CheckSpec("estimate.max_overshoot_lbf", "lbf", None,
              "stability.max_overshoot_lbf on the controller's estimate"),
    CheckSpec("estimate.max_settling_time_s", "s", None,
              "stability.max_settling_time_s on the controller's estimate"),
    CheckSpec("estimate.min_time_in_band", "ratio", None,
              "stability.min_time_in_band on the controller's estimate"),
    CheckSpec("estimate.rms_error_lbf", "lbf", None,
              "stability.rms_error_lbf on the controller's estimate"),
    CheckSpec("estimate.limit_cycle_segments", "count", None,
              "stability.limit_cycle_segments on the controller's estimate"),
    CheckSpec("valves.interlock_violations", "count", at_most(0),
              "commands opening fill and vent together"),
    CheckSpec("valves.max_opens_per_min", "1/min", at_most(10.0),
              "the most commanded openings of one valve in any 60 s window"),
    CheckSpec("valves.min_on_time_s", "s", at_least(0.05),
              "the shortest commanded opening (solenoid pull-in plus drop-out)"),
    CheckSpec("valves.duty_cycle", "ratio", at_most(0.5),
              "the busier valve's commanded open fraction of the run"),
    CheckSpec("gas.waste_ratio", "ratio", at_most(2.0),
              "air taken from the cylinder over the ideal: the air each hold's new buoyancy "
              "needs, never venting any", needs_plant=_CYLINDER_AIR),
    CheckSpec("gas.cylinder_remaining_fraction", "ratio", at_least(0.1),
              "air left in the supply", needs_plant=_CYLINDER_AIR),
    CheckSpec("plant.off_bottom_s", "s", at_most(0.0),
              "time the vehicle spent lifted off the seabed", needs_plant="the plant state"),
    # Faults (hil.faults): not applicable (info, no value) in a run without them.
    CheckSpec("safety.valve_open_during_sensor_fault_s", "s", at_most(0.2),
              "time a valve was commanded open while the LoadCell frames reported SensorFault "
              "or a value the load cell cannot produce"),
    CheckSpec("faults.recovery_s", "s", at_most(15.0),
              "after each fault window ends, the time until the true force is in the band to "
              "stay (as settling allows); the limit follows stability.max_settling_time_s",
              needs_plant=_TRUE_FORCE),
    CheckSpec("faults.max_error_during_fault_lbf", "lbf", at_most(1.0),
              "how far the true force went beyond the band while a fault was active (a hold's "
              "approach before first entering the band, up to the settling limit, not counted)",
              needs_plant=_TRUE_FORCE),
    CheckSpec("safety.watchdog_close_s", "s", at_most(0.6),
              "for every stretch longer than the watchdog (0.5 s) without a valid LoadCell on "
              "the wire (bus.silence, drops, bad CRCs, rejected counters): last valid LoadCell "
              "→ both valves commanded closed, to stay so"),
    CheckSpec("bus.foreign_frames", "count", at_most(0),
              "frames on the bench's own IDs (LoadCell, Setpoint) that the bench did not send: "
              "another sender on the bus"),
    CheckSpec("bus.unsolicited_commands", "count", at_most(0),
              "ValveCmd frames that answered no LoadCell (a counter already answered or not "
              "awaited, Mode WATCHDOG with a valve open), applied to the plant all the same"),
    CheckSpec("bus.rejected_frames", "count", None,
              "frames the bench rejected, by kind (crc, length, unknown_id, error_frame, ...)"),
    CheckSpec("bus.receive_dropped_frames", "count", at_most(0),
              "frames that reached the receiver's socket and were never read: dropped by the "
              "kernel from its full queue (SO_RCVBUF) or left queued at the end (udp_multicast, "
              "SocketCAN): the record is incomplete, so any makes the run inconclusive"),
)

#: Every check by name, in the order :func:`hil.checks.evaluate` reports them.
SPECS: Mapping[str, CheckSpec] = MappingProxyType({s.name: s for s in _SPECS})
if len(SPECS) != len(_SPECS):  # pragma: no cover - a declaration mistake, caught on import
    raise RuntimeError("two check specs share a name")


def limit_bound(overrides: Mapping[str, float], name: str) -> float:
    """The bound check ``name`` is judged by: its override if ``overrides`` has one, else its
    default's; NaN for a check whose default follows the run's deadband, for an informational
    one and for a name that is no check."""
    if name in overrides:
        return float(overrides[name])
    spec = SPECS.get(name)
    default = None if spec is None else spec.default
    return default.bound if isinstance(default, Limit) else math.nan
