"""The record of one run: plain arrays that every check reads.

A live run, a simulated run and a recorded trace all become a :class:`RunRecord`, so the same
check code judges all three.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass
class RunRecord:
    """Everything a run produced, one row per load-cell sample plus event lists.

    Per-sample arrays (all the same length): ``t_s`` (sample time), ``setpoint_lbf``,
    ``deadband_lbf``, ``force_true_lbf`` (the plant's real reaction force), ``force_measured_lbf``
    (what the load cell sent), ``estimate_lbf`` (the controller's, NaN where not reported),
    ``fill``/``vent`` (valve states in force at the sample), ``off_bottom``, ``wet_weight_lbf``,
    ``cylinder_air_kg``, ``air_per_buoyancy_kg_per_lbf`` (what 1 lbf of buoyancy costs in air at
    that depth), ``latency_s`` (LoadCell sent → its ValveCmd received, NaN if missed),
    ``schedule_error_s`` (how late the bench sent the frame; 0 on a simulated clock),
    ``loadcell_sent_ok`` (the LoadCell went on the wire valid, in sequence and at its time; all
    True without bus faults).

    Events: ``valve_t_s``/``valve_fill``/``valve_vent`` (every command applied, at the time it
    took effect), ``valve_unsolicited`` (beside them: the event was made by a ValveCmd that
    answered no LoadCell), ``heartbeat_t_s`` (ControllerStatus arrivals), ``counter_mismatches``,
    ``foreign_frames`` (frames on the bench's own IDs it did not send, by frame name),
    ``unsolicited_commands`` (ValveCmds that answered no LoadCell, by kind; both None where not
    known: a record written before they were counted), ``controller_failures`` (``(t_s, how)``
    for a controller that died, hung or was cut off).

    Faults (:mod:`hil.faults`): ``fill_effective``/``vent_effective`` (the valves' effective
    openings for the commanded ``fill``/``vent``, as flow fractions; NaN where not known),
    ``sensor_fault`` (the LoadCell frame's SensorFault bit), ``reading_invalid`` (a value the
    load cell cannot produce), ``faults`` (the run's fault windows).
    """

    clock: str
    sample_period_s: float
    duration_s: float
    t_s: np.ndarray
    setpoint_lbf: np.ndarray
    deadband_lbf: np.ndarray
    force_true_lbf: np.ndarray
    force_measured_lbf: np.ndarray
    estimate_lbf: np.ndarray
    fill: np.ndarray
    vent: np.ndarray
    off_bottom: np.ndarray
    wet_weight_lbf: np.ndarray
    cylinder_air_kg: np.ndarray
    air_per_buoyancy_kg_per_lbf: np.ndarray
    latency_s: np.ndarray
    schedule_error_s: np.ndarray
    valve_t_s: np.ndarray
    valve_fill: np.ndarray
    valve_vent: np.ndarray
    heartbeat_t_s: np.ndarray
    initial_cylinder_air_kg: float
    final_cylinder_air_kg: float
    initial_buoyancy_lbf: float
    counter_mismatches: int = 0
    foreign_frames: dict[str, int] | None = field(default_factory=dict)
    unsolicited_commands: dict[str, int] | None = field(default_factory=dict)
    valve_unsolicited: np.ndarray | None = None
    controller_failures: list[tuple[float, str]] = field(default_factory=list)
    fill_effective: np.ndarray | None = None
    vent_effective: np.ndarray | None = None
    sensor_fault: np.ndarray | None = None
    reading_invalid: np.ndarray | None = None
    loadcell_sent_ok: np.ndarray | None = None
    #: The run's fault windows (:class:`hil.faults.FaultWindow`), empty for a healthy run.
    faults: tuple = ()
    #: check name -> why the controller's protocol does not let it be judged (no echo counter,
    #: no heartbeat: ``hil.protocol.contract``); those checks are reported unjudged.
    not_judged: dict[str, str] = field(default_factory=dict)
    #: When the controller's watchdog closes took effect (sample times: Mode WATCHDOG, or a
    #: close re-echoing an answered counter); None: not known (a record kept before them).
    watchdog_close_t_s: np.ndarray | None = None
    #: Wall clock: the longest time between two LoadCells the bench sent one after the other
    #: (a fault's silence excepted), and the sample time of the second; NaN: not measured (a
    #: bystander's record, a bus log). What the controller's watchdog times, in either clock.
    loadcell_gap_max_s: float = math.nan
    loadcell_gap_at_s: float = math.nan
    #: ``(t_s, gap_s)`` of each such gap of at least :data:`hil.checks.builder.GAP_NOTE_S`.
    loadcell_gaps: tuple = ()
    #: The mapping's reply contract (``echo``, ``any``, ``event``: :mod:`hil.protocol.mapping`):
    #: under ``event`` no reply is owed, so only the commands and heartbeats show a controller.
    reply_contract: str = "echo"

    def __post_init__(self) -> None:
        n = self.t_s.size
        for name in ("fill_effective", "vent_effective"):
            if getattr(self, name) is None:
                setattr(self, name, np.full(n, np.nan))
        for name in ("sensor_fault", "reading_invalid"):
            if getattr(self, name) is None:
                setattr(self, name, np.zeros(n, dtype=bool))
        if self.loadcell_sent_ok is None:
            self.loadcell_sent_ok = np.ones(n, dtype=bool)
        if self.valve_unsolicited is None:
            self.valve_unsolicited = np.zeros(self.valve_t_s.size, dtype=bool)

    @property
    def samples(self) -> int:
        return int(self.t_s.size)
