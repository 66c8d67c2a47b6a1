"""The trace row: one sample of a run, by name.

:class:`TraceRow` is the one declaration of what a sample holds. The column names of
``trace.csv`` (:data:`COLUMNS`), which of them are booleans (:data:`BOOL_COLUMNS`), the
:class:`~hil.checks.builder.RecordBuilder`'s arrays and the dashboard's columns all derive from
it, so a column is added here and nowhere else, and no module reads or patches a row by position.

A named tuple rather than a dataclass: the real-time loop builds one per sample, a tuple is the
cheapest object that can carry names, and numpy turns a list of them into a 2-D array as it would
plain tuples.
"""

import math
from typing import NamedTuple


class TraceRow(NamedTuple):
    """One sample: what the bench sent, what the plant did and how the controller answered.

    Where the bus cannot know a value (the true force seen by a bystander, the reply to a
    LoadCell frame that was never answered) it is NaN.
    """

    t_s: float  #: the sample time (run time)
    setpoint_lbf: float  #: the setpoint in force at the sample
    deadband_lbf: float  #: the deadband sent to the controller
    force_true_lbf: float  #: the plant's true reaction force
    force_measured_lbf: float  #: what the load cell sent
    estimate_lbf: float  #: the controller's estimate in its reply (NaN: no reply)
    fill: bool  #: the fill valve after the reply (as before it, if none came)
    vent: bool  #: the vent valve, likewise
    off_bottom: bool  #: the vehicle has lifted off the seafloor
    wet_weight_lbf: float  #: the vehicle's weight in water
    cylinder_air_kg: float  #: air left in the supply cylinder
    air_per_buoyancy_kg_per_lbf: float  #: air it takes for one lbf of buoyancy at this depth
    latency_s: float  #: LoadCell sent to its ValveCmd received, wall clock (NaN: missed)
    schedule_error_s: float  #: how late the LoadCell left against its deadline
    #: The fill valve's effective opening for the row's command (flow as a fraction of a
    #: healthy open valve's; it differs from ``fill`` under a valve, supply or chamber fault,
    #: :mod:`hil.faults.plant`). NaN where not known (seen from the bus).
    fill_effective: float = math.nan
    vent_effective: float = math.nan  #: the vent valve's, likewise
    sensor_fault: bool = False  #: the LoadCell frame's SensorFault bit
    #: The LoadCell frame carried a value the load cell cannot produce (outside its range or
    #: the DBC's), without the fault bit.
    reading_invalid: bool = False
    #: the LoadCell went on the wire valid, in sequence and at its time (False: a bus fault
    #: silenced, dropped, corrupted or reordered it; ``safety.watchdog_close_s`` reads it)
    loadcell_sent_ok: bool = True

    def with_reply(
        self, estimate_lbf: float, fill: bool, vent: bool, latency_s: float
    ) -> "TraceRow":
        """This row with the reply's fields filled in.

        The same as ``self._replace(estimate_lbf=..., fill=..., vent=..., latency_s=...)`` at a
        fifth of its cost: the loop calls it once per sample."""
        cells = list(self)
        cells[_ESTIMATE], cells[_FILL], cells[_VENT], cells[_LATENCY] = (
            estimate_lbf, fill, vent, latency_s)
        return _tuple_new(TraceRow, cells)

    def with_effective(self, fill_effective: float, vent_effective: float) -> "TraceRow":
        """This row with the valves' effective openings filled in (as cheap as
        :meth:`with_reply`)."""
        cells = list(self)
        cells[_FILL_EFFECTIVE], cells[_VENT_EFFECTIVE] = fill_effective, vent_effective
        return _tuple_new(TraceRow, cells)


#: The columns of ``trace.csv`` (its header) and of a record, in order.
COLUMNS: tuple[str, ...] = TraceRow._fields
#: The columns that hold booleans (written 0/1).
BOOL_COLUMNS: frozenset[str] = frozenset(
    name for name, kind in TraceRow.__annotations__.items() if kind is bool)
#: The columns of ``trace.csv``: :data:`COLUMNS`, then ``faults``, the fault kinds active at
#: the sample joined by ``+`` (:meth:`hil.faults.FaultSchedule.names_at`; the record holds the
#: windows themselves, so the column is written, never read back as data).
TRACE_COLUMNS: tuple[str, ...] = (*COLUMNS, "faults")
#: The columns of a trace written before the fault columns existed (read with their defaults).
LEGACY_COLUMNS: tuple[str, ...] = COLUMNS[: COLUMNS.index("fill_effective")]
#: Column name → its index, for code that holds rows as a 2-D array (one column per name).
INDEX: dict[str, int] = {name: i for i, name in enumerate(COLUMNS)}

_ESTIMATE, _FILL, _VENT, _LATENCY, _FILL_EFFECTIVE, _VENT_EFFECTIVE = (
    INDEX[name] for name in ("estimate_lbf", "fill", "vent", "latency_s", "fill_effective",
                             "vent_effective"))
_tuple_new = tuple.__new__
