"""Builds a :class:`RunRecord` row by row while a run goes (or from a recorded trace)."""

from __future__ import annotations

import numpy as np

from hil.checks.record import RunRecord
from hil.trace import BOOL_COLUMNS, COLUMNS, TraceRow

__all__ = ["BOOL_COLUMNS", "COLUMNS", "RecordBuilder", "TraceRow"]

_DEFAULTS = TraceRow._field_defaults


class RecordBuilder:
    """Collects rows and events; :meth:`build` returns the :class:`RunRecord`.

    Args:
        clock: ``"fast"`` (simulated) or ``"realtime"``.
        sample_period_s: the load cell's period.
        initial_cylinder_air_kg: the supply at the start.
        initial_buoyancy_lbf: the chamber's buoyancy at the start.
    """

    def __init__(
        self,
        clock: str,
        sample_period_s: float,
        initial_cylinder_air_kg: float,
        initial_buoyancy_lbf: float,
    ):
        self.clock = clock
        self.sample_period_s = sample_period_s
        self.initial_cylinder_air_kg = initial_cylinder_air_kg
        self.initial_buoyancy_lbf = initial_buoyancy_lbf
        self.rows: list[TraceRow] = []
        self.valve_events: list[tuple[float, bool, bool]] = []
        self.heartbeats: list[float] = []
        self.counter_mismatches = 0
        #: Frames on the bench's own IDs it did not send, by frame name; None: not known (a
        #: record written before they were counted).
        self.foreign_frames: dict[str, int] | None = {}
        #: ValveCmds that answered no LoadCell, by kind (hil.runner.pairing); None: not known.
        self.unsolicited_commands: dict[str, int] | None = {}
        #: Indices into ``valve_events`` of the events unsolicited commands made.
        self.unsolicited_events: list[int] = []
        self.controller_failures: list[tuple[float, str]] = []
        self.final_cylinder_air_kg = initial_cylinder_air_kg
        #: The run's fault windows (hil.faults.FaultWindow).
        self.faults: tuple = ()

    def add_row(self, row: TraceRow) -> None:
        """One sample."""
        self.rows.append(row)

    def build(self, duration_s: float | None = None) -> RunRecord:
        """The record of what was collected so far."""
        columns = {}
        data = list(zip(*self.rows, strict=True)) if self.rows else [()] * len(COLUMNS)
        # Rows of plain tuples without the fault columns (older callers) get their defaults.
        n = len(self.rows)
        data += [(_DEFAULTS[name],) * n for name in COLUMNS[len(data):]]
        for name, values in zip(COLUMNS, data, strict=True):
            dtype = bool if name in BOOL_COLUMNS else float
            columns[name] = np.asarray(values, dtype=dtype)
        if duration_s is None:
            duration_s = (
                float(columns["t_s"][-1]) + self.sample_period_s if self.rows else 0.0
            )
        return self._record(columns, duration_s, self.final_cylinder_air_kg)

    def build_from(self, data: np.ndarray) -> RunRecord:
        """The record of the first ``len(data)`` rows, given already converted to floats (one
        column per :data:`COLUMNS` name), while the run may still go: a live view converts
        only its new rows. Until the run ends the final air is the last row's."""
        columns = {
            name: data[:, i].astype(bool) if name in BOOL_COLUMNS else data[:, i].copy()
            for i, name in enumerate(COLUMNS)
        }
        n = data.shape[0]
        duration_s = float(data[-1, 0]) + self.sample_period_s if n else 0.0
        air = COLUMNS.index("cylinder_air_kg")
        final_air_kg = float(data[-1, air]) if n else self.initial_cylinder_air_kg
        return self._record(columns, duration_s, final_air_kg)

    def _record(
        self, columns: dict[str, np.ndarray], duration_s: float, final_air_kg: float
    ) -> RunRecord:
        # The events copied once: a running loop may append to them meanwhile.
        events = list(self.valve_events)
        unsolicited = np.zeros(len(events), dtype=bool)
        marked = [i for i in list(self.unsolicited_events) if 0 <= i < len(events)]
        unsolicited[marked] = True
        return RunRecord(
            clock=self.clock,
            sample_period_s=self.sample_period_s,
            duration_s=duration_s,
            **columns,
            valve_t_s=np.asarray([e[0] for e in events], dtype=float),
            valve_fill=np.asarray([e[1] for e in events], dtype=bool),
            valve_vent=np.asarray([e[2] for e in events], dtype=bool),
            valve_unsolicited=unsolicited,
            heartbeat_t_s=np.asarray(list(self.heartbeats), dtype=float),
            initial_cylinder_air_kg=self.initial_cylinder_air_kg,
            final_cylinder_air_kg=final_air_kg,
            initial_buoyancy_lbf=self.initial_buoyancy_lbf,
            counter_mismatches=self.counter_mismatches,
            foreign_frames=None if self.foreign_frames is None else dict(self.foreign_frames),
            unsolicited_commands=None if self.unsolicited_commands is None
            else dict(self.unsolicited_commands),
            controller_failures=list(self.controller_failures),
            faults=tuple(self.faults),
        )
