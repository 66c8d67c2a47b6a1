"""Builds a :class:`RunRecord` row by row while a run goes (or from a recorded trace)."""

from __future__ import annotations

import numpy as np

from hil.checks.record import RunRecord
from hil.trace import BOOL_COLUMNS, COLUMNS, TraceRow

__all__ = ["BOOL_COLUMNS", "COLUMNS", "RecordBuilder", "TraceRow"]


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
        self.controller_failures: list[tuple[float, str]] = []
        self.final_cylinder_air_kg = initial_cylinder_air_kg

    def add_row(self, row: TraceRow) -> None:
        """One sample."""
        self.rows.append(row)

    def build(self, duration_s: float | None = None) -> RunRecord:
        """The record of what was collected so far."""
        columns = {}
        data = list(zip(*self.rows, strict=True)) if self.rows else [()] * len(COLUMNS)
        for name, values in zip(COLUMNS, data, strict=True):
            dtype = bool if name in BOOL_COLUMNS else float
            columns[name] = np.asarray(values, dtype=dtype)
        events = self.valve_events
        if duration_s is None:
            duration_s = (
                float(columns["t_s"][-1]) + self.sample_period_s if self.rows else 0.0
            )
        return RunRecord(
            clock=self.clock,
            sample_period_s=self.sample_period_s,
            duration_s=duration_s,
            **columns,
            valve_t_s=np.asarray([e[0] for e in events], dtype=float),
            valve_fill=np.asarray([e[1] for e in events], dtype=bool),
            valve_vent=np.asarray([e[2] for e in events], dtype=bool),
            heartbeat_t_s=np.asarray(self.heartbeats, dtype=float),
            initial_cylinder_air_kg=self.initial_cylinder_air_kg,
            final_cylinder_air_kg=self.final_cylinder_air_kg,
            initial_buoyancy_lbf=self.initial_buoyancy_lbf,
            counter_mismatches=self.counter_mismatches,
            controller_failures=list(self.controller_failures),
        )

