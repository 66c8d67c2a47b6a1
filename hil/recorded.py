"""A recorded run, judged again from its files alone.

A run folder written by ``hil run`` holds ``trace.csv`` (one row per sample, the fields of
:class:`hil.trace.TraceRow`), ``report.json`` (whose ``record`` section carries what the
trace does not: clock, sample period, duration, the cylinder's air, the counter mismatches, the
limits) and the bus log (whose ValveCmd and ControllerStatus frames give the valve events and the
heartbeats at the times the bench applied them). :func:`load_run` rebuilds the
:class:`~hil.checks.record.RunRecord` from those three, so :func:`judge_record` gives the same
figures the run reported.

With only a bus log, :func:`load_bus_log` builds what a bystander can know
(:class:`hil.observer.BusObserver`); the checks that need the true plant state are reported as
not judged, with the reason.
"""

from __future__ import annotations

import csv
import json
import math
import struct
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import numpy as np

from hil.checks import Measurement, Outcome, RunRecord, Verdict, evaluate, verdict
from hil.checks.builder import RecordBuilder
from hil.errors import ConfigError
from hil.observer import needs_plant, observe_log
from hil.protocol import Codec, ControllerStatus, FrameError, ValveCmd, load_codec
from hil.runner.recorder import REPORT_NAME, TRACE_NAME
from hil.trace import BOOL_COLUMNS, COLUMNS, TraceRow

#: Bus log suffixes python-can reads (``can.LogReader``), in the order a folder is searched.
BUS_LOG_SUFFIXES = (".blf", ".asc", ".log", ".trc", ".mf4", ".db", ".csv")


@dataclass
class RecordedRun:
    """A run read back from files.

    Attributes:
        source: the folder or bus log it came from.
        record: the rebuilt record.
        limits: the limit overrides the run was judged with.
        rejected: rejected frames by kind (``bus.rejected_frames``).
        aborted: the run was cut short.
        has_true_force: False when only a bus log was there (no plant state).
        report: ``report.json``, if there was one.
        bus_log: the bus log used, if any.
        notes: what could not be rebuilt, for the user.
    """

    source: Path
    record: RunRecord
    limits: dict[str, float] = field(default_factory=dict)
    rejected: dict[str, int] = field(default_factory=dict)
    aborted: bool = False
    has_true_force: bool = True
    report: dict[str, Any] | None = None
    bus_log: Path | None = None
    notes: list[str] = field(default_factory=list)

    def judge(self) -> tuple[list[Measurement], Verdict]:
        """Every check and the verdict, as ``hil run`` computes them."""
        measurements = judge_record(self.record, self.limits, rejected=self.rejected,
                                    has_true_force=self.has_true_force)
        return measurements, verdict(measurements, aborted=self.aborted)


def judge_record(
    record: RunRecord,
    limits: Mapping[str, float] | None = None,
    *,
    rejected: Mapping[str, int] | None = None,
    has_true_force: bool = True,
) -> list[Measurement]:
    """The checks of ``hil run`` on ``record``, plus ``bus.rejected_frames``.

    Without the true force (a record seen from the bus), the checks that need the plant are
    returned unjudged (outcome INFO, value NaN) with the reason as their detail, so a table shows
    every check and says why some are missing.
    """
    measurements = evaluate(record, limits, rejected=dict(rejected or {}))
    if has_true_force:
        return measurements
    out = []
    for m in measurements:
        why = needs_plant(m.name)
        if why is not None:
            m = Measurement(m.name, math.nan, m.unit, m.limit, Outcome.INFO, None, why)
        elif m.name == "timing.bench_schedule_error_p99_us":
            m = Measurement(m.name, m.value, m.unit, m.limit, m.outcome, m.at_s,
                            "LoadCell intervals against the 100 ms period (the sender's own "
                            "schedule, seen from the bus)")
        out.append(m)
    return out


def not_judged(measurements: list[Measurement]) -> list[Measurement]:
    """The measurements that could not be judged (no value, no outcome)."""
    return [m for m in measurements
            if m.outcome is Outcome.INFO and math.isnan(m.value) and needs_plant(m.name)]


# -- reading the files ------------------------------------------------------------------------


def read_trace(path: str | Path) -> list[TraceRow]:
    """The rows of a ``trace.csv``.

    Raises:
        ConfigError: if the file is missing or its header is not the bench's columns.
    """
    path = Path(path)
    bools = [name in BOOL_COLUMNS for name in COLUMNS]
    try:
        handle = path.open(newline="")
    except FileNotFoundError:
        raise ConfigError("no such file", source=str(path)) from None
    with handle:
        reader = csv.reader(handle)
        header = next(reader, None)
        if header is None or tuple(header) != COLUMNS:
            raise ConfigError(f"not a bench trace: expected the columns {', '.join(COLUMNS)}; "
                              f"got {', '.join(header or ['nothing'])}", source=str(path))
        rows = []
        for line, cells in enumerate(reader, start=2):
            if len(cells) != len(COLUMNS):
                raise ConfigError(f"line {line}: {len(cells)} cells, expected {len(COLUMNS)}",
                                  source=str(path))
            try:
                rows.append(TraceRow._make(
                    bool(int(c)) if is_bool else (float(c) if c != "" else math.nan)
                    for c, is_bool in zip(cells, bools, strict=True)))
            except ValueError as error:
                raise ConfigError(f"line {line}: {error}", source=str(path)) from None
    return rows


def find_bus_log(folder: str | Path) -> Path | None:
    """The bus log in a run folder (``bus.*`` first), or None."""
    folder = Path(folder)
    candidates = [p for p in sorted(folder.iterdir())
                  if p.is_file() and p.suffix.lower() in BUS_LOG_SUFFIXES
                  and p.name != TRACE_NAME]
    candidates.sort(key=lambda p: (p.stem != "bus", BUS_LOG_SUFFIXES.index(p.suffix.lower())))
    return candidates[0] if candidates else None


def bus_events(
    path: str | Path, codec: Codec | None = None
) -> tuple[list[tuple[float, bool, bool]], list[float]]:
    """The valve events and heartbeats of a bench's bus log, as the closed loop recorded them.

    Every decodable ValveCmd is a command applied at its logged time (an event when it changed
    the valves, and the first one); every decodable ControllerStatus is a heartbeat.
    """
    codec = codec or load_codec()
    valve_id = codec.frame_id(ValveCmd)
    status_id = codec.frame_id(ControllerStatus)
    events: list[tuple[float, bool, bool]] = []
    beats: list[float] = []
    valves = (False, False)
    with can.LogReader(str(path)) as reader:
        for msg in reader:
            if msg.arbitration_id not in (valve_id, status_id) or msg.is_extended_id \
                    or msg.is_error_frame or msg.is_remote_frame:
                continue
            try:
                frame = codec.decode(msg)
            except FrameError:
                continue
            t = float(msg.timestamp)
            if isinstance(frame, ValveCmd):
                if (frame.fill, frame.vent) != valves or not events:
                    valves = (frame.fill, frame.vent)
                    events.append((t, frame.fill, frame.vent))
            else:
                beats.append(t)
    return events, beats


def _read_report(path: Path) -> dict[str, Any]:
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise ConfigError(f"not valid JSON: {error}", source=str(path)) from None


def load_run(folder: str | Path, codec: Codec | None = None) -> RecordedRun:
    """Rebuild the record of the run in ``folder`` (``trace.csv``, ``report.json``, bus log).

    Raises:
        ConfigError: naming the file, if the folder is no run folder.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise ConfigError("no such folder", source=str(folder))
    trace = folder / TRACE_NAME
    report_path = folder / REPORT_NAME
    log = find_bus_log(folder)
    if not trace.exists():
        if log is not None:
            return load_bus_log(log, codec)
        raise ConfigError(f"no {TRACE_NAME} and no bus log here: not a run folder",
                          source=str(folder))
    notes: list[str] = []
    report = _read_report(report_path) if report_path.exists() else None
    named = ((report or {}).get("bus") or {}).get("log")
    if named and (folder / named).is_file():
        log = folder / named  # the report says which log is the run's
    section = (report or {}).get("record")
    rows = read_trace(trace)
    period = _period(rows)
    if section is None:
        notes.append(f"no {REPORT_NAME} with a 'record' section: the cylinder's air, the "
                     "counter mismatches and the limits are unknown (gas checks are not "
                     "meaningful, counter mismatches counted as 0, default limits)")
        section = {"clock": "realtime", "sample_period_s": period,
                   "duration_s": rows[-1].t_s + period if rows else 0.0,
                   "initial_cylinder_air_kg": math.nan, "final_cylinder_air_kg": math.nan,
                   "initial_buoyancy_lbf": math.nan, "counter_mismatches": 0, "limits": {}}
    try:
        builder = RecordBuilder(section["clock"], float(section["sample_period_s"]),
                                float(section["initial_cylinder_air_kg"]),
                                float(section["initial_buoyancy_lbf"]))
        builder.final_cylinder_air_kg = float(section["final_cylinder_air_kg"])
        builder.counter_mismatches = int(section["counter_mismatches"])
        builder.controller_failures = [
            (float(f["t_s"]), str(f["how"]))
            for f in (report or {}).get("controller_failures", [])]
        duration_s = float(section["duration_s"])
    except (KeyError, TypeError, ValueError) as error:
        raise ConfigError(
            f"the 'record' section is not one hil run writes ({type(error).__name__}: "
            f"{error}); expected the keys of docs/report.md", source=str(report_path)) from None
    builder.rows = rows
    if log is not None:
        try:
            builder.valve_events, builder.heartbeats = bus_events(log, codec)
        except (OSError, ValueError, EOFError, struct.error) as error:
            raise ConfigError(f"not a bus log python-can can read: {error}",
                              source=str(log)) from None
    else:
        notes.append("no bus log: valve events are taken from the trace's samples and there "
                     "are no heartbeats (timing.heartbeat_period_max_s fails)")
        builder.valve_events = _events_from_trace(rows)
    record = builder.build(duration_s)
    return RecordedRun(
        source=folder, record=record, limits=dict(section.get("limits") or {}),
        rejected=dict(((report or {}).get("bus") or {}).get("rejected") or {}),
        aborted=bool((report or {}).get("aborted", False)), report=report, bus_log=log,
        notes=notes)


def load_bus_log(path: str | Path, codec: Codec | None = None) -> RecordedRun:
    """What can be known from a bus log alone (no true force, no plant state)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError("no such file", source=str(path))
    try:
        observer = observe_log(path, codec)
    except (ValueError, OSError, NotImplementedError) as error:
        raise ConfigError(f"python-can cannot read this bus log: {error}",
                          source=str(path)) from None
    notes = ["only a bus log: the true plant force and the cylinder's air are not on the bus, "
             "so the stability, gas and off-bottom checks are not judged"]
    if observer.before_setpoint:
        notes.append(f"{observer.before_setpoint} LoadCell frames came before the first "
                     "Setpoint and are not judged")
    if not observer.builder.rows:
        notes.append("no LoadCell frame with a known setpoint in this log")
    return RecordedRun(source=path, record=observer.record(), rejected=dict(observer.rejected),
                       has_true_force=False, bus_log=path, notes=notes)


def load(path: str | Path, codec: Codec | None = None) -> RecordedRun:
    """A run folder (:func:`load_run`) or a bus log (:func:`load_bus_log`)."""
    path = Path(path)
    return load_run(path, codec) if path.is_dir() else load_bus_log(path, codec)


def _period(rows: list[TraceRow]) -> float:
    if len(rows) < 2:
        return 0.1
    t = np.asarray([r.t_s for r in rows])
    return float(np.median(np.diff(t)))


def _events_from_trace(rows: list[TraceRow]) -> list[tuple[float, bool, bool]]:
    events: list[tuple[float, bool, bool]] = []
    for row in rows:
        state = (bool(row.fill), bool(row.vent))
        if not events or state != events[-1][1:]:
            events.append((row.t_s, *state))
    return events
