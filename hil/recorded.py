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
import io
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hil.checks import Measurement, Outcome, RunRecord, Verdict, evaluate, verdict
from hil.checks.builder import RecordBuilder
from hil.errors import ConfigError
from hil.faults.parse import faults_from_report
from hil.files import read_text
from hil.observer import BusObserver, needs_plant
from hil.protocol import Codec, ControllerStatus, FrameError, ValveCmd, load_codec
from hil.replay import log_messages
from hil.runner.recorder import INCOMPLETE, REPORT_NAME, TRACE_NAME, file_digest
from hil.trace import BOOL_COLUMNS, COLUMNS, LEGACY_COLUMNS, TRACE_COLUMNS, TraceRow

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
        receive_dropped: frames the receiver's socket dropped (``bus.receive_dropped_frames``),
            None where the run's bus could not tell or its report does not say.
        aborted: the run was cut short.
        incomplete: the record does not cover its scenario (the run did not finish, or its
            trace is shorter than the scenario): the verdict is then ``incomplete``.
        has_true_force: False when only a bus log was there (no plant state).
        report: ``report.json``, if there was one.
        bus_log: the bus log used, if any.
        notes: what could not be rebuilt, for the user.
    """

    source: Path
    record: RunRecord
    limits: dict[str, float] = field(default_factory=dict)
    rejected: dict[str, int] = field(default_factory=dict)
    receive_dropped: int | None = None
    aborted: bool = False
    incomplete: bool = False
    has_true_force: bool = True
    report: dict[str, Any] | None = None
    bus_log: Path | None = None
    notes: list[str] = field(default_factory=list)
    #: Checks these files cannot judge although they hold their figures, by name, with why.
    unjudged: dict[str, str] = field(default_factory=dict)

    def judge(self) -> tuple[list[Measurement], Verdict]:
        """Every check and the verdict, as ``hil run`` computes them."""
        if self.incomplete and not self.record.samples:
            return [], verdict([], incomplete=True)  # killed before its first sample
        measurements = judge_record(self.record, self.limits, rejected=self.rejected,
                                    receive_dropped=self.receive_dropped,
                                    has_true_force=self.has_true_force,
                                    unjudged=self.unjudged)
        return measurements, verdict(measurements, aborted=self.aborted,
                                     incomplete=self.incomplete)


def judge_record(
    record: RunRecord,
    limits: Mapping[str, float] | None = None,
    *,
    rejected: Mapping[str, int] | None = None,
    receive_dropped: int | None = None,
    has_true_force: bool = True,
    unjudged: Mapping[str, str] | None = None,
) -> list[Measurement]:
    """The checks of ``hil run`` on ``record``, plus ``bus.rejected_frames``.

    Without the true force (a record seen from the bus), the checks that need the plant are
    returned unjudged (outcome INFO, value NaN) with the reason as their detail, so a table shows
    every check and says why some are missing; so are the checks named in ``unjudged``.
    """
    measurements = evaluate(record, limits, rejected=dict(rejected or {}),
                            receive_dropped=receive_dropped)
    unjudged = dict(unjudged or {})
    if has_true_force and not unjudged:
        return measurements
    out = []
    for m in measurements:
        why = unjudged.get(m.name) or (None if has_true_force else needs_plant(m.name))
        if why is not None:
            m = Measurement(m.name, math.nan, m.unit, m.limit, Outcome.INFO, None, why)
        elif m.name == "timing.bench_schedule_error_p99_us" and not has_true_force:
            m = Measurement(m.name, m.value, m.unit, m.limit, m.outcome, m.at_s,
                            "LoadCell intervals against the 100 ms period (the sender's own "
                            "schedule, seen from the bus)")
        out.append(m)
    return out


def not_judged(measurements: list[Measurement]) -> list[Measurement]:
    """The measurements that could not be judged (no value, no outcome)."""
    return [m for m in measurements
            if m.outcome is Outcome.INFO and math.isnan(m.value) and m.limit is not None]


# -- reading the files ------------------------------------------------------------------------


def read_trace(path: str | Path) -> list[TraceRow]:
    """The rows of a ``trace.csv``.

    Raises:
        ConfigError: naming the file and line, if the file is missing or no regular file, its
            header is not the bench's columns, a cell is no number (or a boolean no 0/1), a
            value other than ``estimate_lbf`` and ``latency_s`` is missing or not finite, or the
            times do not increase.
    """
    path = Path(path)
    text = read_text(path, f"a bench trace ({TRACE_NAME})", max_bytes=MAX_TRACE_BYTES)
    source = str(path)
    reader = csv.reader(io.StringIO(text, newline=""))
    try:
        header = next(reader, None)
        # A trace from before the fault columns has their defaults; the faults column is
        # derived from the report's windows, never read.
        names = tuple(header or ())
        if names not in (TRACE_COLUMNS, LEGACY_COLUMNS):
            raise ConfigError(f"not a bench trace: expected the columns "
                              f"{', '.join(TRACE_COLUMNS)}; "
                              f"got {', '.join(header or ['nothing'])}", source=source)
        width = len(names)
        read = COLUMNS[:width] if width <= len(COLUMNS) else COLUMNS
        rows = []
        last_t = -math.inf
        for line, cells in enumerate(reader, start=2):
            if len(cells) != width:
                raise ConfigError(f"line {line}: {len(cells)} cells, expected {width}",
                                  source=source)
            row = TraceRow(*(_cell(c, kind, line, name, source)
                             for c, kind, name in zip(cells, _KINDS, read, strict=False)))
            t = row.t_s
            if not t > last_t:
                raise ConfigError(
                    f"line {line}: t_s = {t!r} does not come after {last_t!r}; expected "
                    "increasing sample times (a sorted trace without duplicates)", source=source)
            last_t = t
            rows.append(row)
    except csv.Error as error:
        raise ConfigError(f"not CSV: {error}", source=source) from None
    return rows


#: Per column: "bool" (0/1), "optional" (a number or empty), "number" (a finite number).
_KINDS = tuple("bool" if name in BOOL_COLUMNS
               else "optional" if name in ("estimate_lbf", "latency_s", "fill_effective",
                                           "vent_effective") else "number"
               for name in COLUMNS)
#: A 7-day run at 10 Hz writes about 1 GB of trace; anything larger is not the bench's.
MAX_TRACE_BYTES = 2 * 1024**3


def _cell(text: str, kind: str, line: int, name: str, source: str) -> float | bool:
    if kind == "bool":
        if text not in ("0", "1"):
            raise ConfigError(f"line {line}: {name} = {text!r}; expected 0 or 1", source=source)
        return text == "1"
    if text == "" and kind == "optional":
        return math.nan
    try:
        value = float(text)
    except ValueError:
        value = None
    if value is None or not math.isfinite(value):
        allowed = "a finite number or empty" if kind == "optional" else "a finite number"
        raise ConfigError(f"line {line}: {name} = {text!r}; expected {allowed}", source=source)
    return value


def find_bus_log(folder: str | Path) -> Path | None:
    """The bus log in a run folder (``bus.*`` first), or None."""
    folder = Path(folder)
    candidates = [p for p in sorted(folder.iterdir())
                  if p.is_file() and p.suffix.lower() in BUS_LOG_SUFFIXES
                  and p.name != TRACE_NAME]
    candidates.sort(key=lambda p: (p.stem != "bus", BUS_LOG_SUFFIXES.index(p.suffix.lower())))
    return candidates[0] if candidates else None


def bus_events(
    path: str | Path, codec: Codec | None = None, *, unclosed_ok: bool = False
) -> tuple[list[tuple[float, bool, bool]], list[float]]:
    """The valve events and heartbeats of a bench's bus log, as the closed loop recorded them
    (``unclosed_ok``: as :func:`hil.replay.log_messages`, for a run known to be incomplete).

    Every decodable ValveCmd is a command applied at its logged time (an event when it changed
    the valves, and the first one); every decodable ControllerStatus is a heartbeat.
    """
    codec = codec or load_codec()
    wanted = {codec.frame_key(ValveCmd)}
    if codec.has(ControllerStatus):
        wanted.add(codec.frame_key(ControllerStatus))
    events: list[tuple[float, bool, bool]] = []
    beats: list[float] = []
    valves = (False, False)
    for msg in log_messages(path, unclosed_ok=unclosed_ok):
        if (msg.arbitration_id, msg.is_extended_id) not in wanted \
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
    """``report.json``, checked for the types :func:`load_run` relies on."""
    text = read_text(path, f"a run's {REPORT_NAME}")
    try:
        report = json.loads(text, parse_constant=_no_constant)
    except (json.JSONDecodeError, RecursionError) as error:
        raise ConfigError(f"not valid JSON: {error}", source=str(path)) from None
    except ValueError as error:
        raise ConfigError(str(error), source=str(path)) from None
    check_report_types(report, str(path))
    return report


def _no_constant(name: str) -> None:
    raise ValueError(f"{name} is not JSON; expected a number or null")


def _expect(value: Any, types: type | tuple[type, ...], what: str, where: str,
            source: str) -> None:
    ok = isinstance(value, types) and not (
        isinstance(value, bool) and bool not in (types if isinstance(types, tuple) else (types,)))
    if not ok:
        raise ConfigError(f"got {value!r}; expected {what}", source=source, field=where)


def check_report_types(report: Any, source: str) -> None:
    """Refuse a ``report.json`` whose fields have other types than ``hil run`` writes
    (``"aborted": "false"`` is a string, and ``bool("false")`` is True).

    Raises:
        ConfigError: naming the file and the field, and the type expected.
    """
    _expect(report, dict, "a JSON object (docs/report.md)", "", source)
    number = (int, float)
    if "aborted" in report:
        _expect(report["aborted"], bool, "true or false", "aborted", source)
    if "verdict" in report:
        _expect(report["verdict"], str, "a string", "verdict", source)
    for key in ("bus", "record"):
        if key in report and report[key] is not None:
            _expect(report[key], dict, "a JSON object", key, source)
    bus = report.get("bus") or {}
    if bus.get("log") is not None:
        _expect(bus["log"], str, "a file name", "bus.log", source)
        if Path(bus["log"]).name != bus["log"]:
            raise ConfigError(f"got {bus['log']!r}; expected a file name inside the run folder",
                              source=source, field="bus.log")
    if bus.get("rejected") is not None:
        _expect(bus["rejected"], dict, "a JSON object of kind: count", "bus.rejected", source)
        for kind, count in bus["rejected"].items():
            _expect(count, int, "a whole number", f"bus.rejected.{kind}", source)
    if bus.get("receive_dropped") is not None:
        _expect(bus["receive_dropped"], int, "a whole number", "bus.receive_dropped", source)
    section = report.get("record")
    if section is not None:
        try:
            _check_record_section(section, source)
        except ConfigError as error:
            raise ConfigError(f"the 'record' section is not one hil run writes "
                              f"(docs/report.md): {error.message}", source=source,
                              field=error.field) from None
    failures = report.get("controller_failures", [])
    _expect(failures, list, "a list", "controller_failures", source)
    for i, failure in enumerate(failures):
        _expect(failure, dict, "an object with t_s and how", f"controller_failures[{i}]", source)
        _expect(failure.get("t_s"), number, "a number", f"controller_failures[{i}].t_s", source)


def _check_record_section(section: Any, source: str) -> None:
    number = (int, float)
    _expect(section, dict, "a JSON object", "record", source)
    _expect(section.get("clock"), str, "'fast' or 'realtime'", "record.clock", source)
    if section["clock"] not in ("fast", "realtime"):
        raise ConfigError(f"got {section['clock']!r}; expected 'fast' or 'realtime'",
                          source=source, field="record.clock")
    for key, low in (("sample_period_s", 0.0), ("duration_s", None)):
        value = section.get(key)
        _expect(value, number, "a number", f"record.{key}", source)
        if not math.isfinite(value) or value < 0 or (low is not None and value <= low):
            raise ConfigError(f"got {value!r}; expected a finite number "
                              f"{'>' if low is not None else '>='} 0",
                              source=source, field=f"record.{key}")
    for key in ("initial_cylinder_air_kg", "final_cylinder_air_kg", "initial_buoyancy_lbf"):
        if section.get(key) is not None:
            _expect(section[key], number, "a number or null", f"record.{key}", source)
    _expect(section.get("counter_mismatches", 0), int, "a whole number",
            "record.counter_mismatches", source)
    for key in ("foreign_frames", "unsolicited_commands"):
        if section.get(key) is not None:
            _expect(section[key], dict, "a JSON object of kind: count", f"record.{key}", source)
            for kind, count in section[key].items():
                _expect(count, int, "a whole number", f"record.{key}.{kind}", source)
    if section.get("unsolicited_valve_events") is not None:
        _expect(section["unsolicited_valve_events"], list, "a list of valve event indices",
                "record.unsolicited_valve_events", source)
        for i, index in enumerate(section["unsolicited_valve_events"]):
            _expect(index, int, "a whole number", f"record.unsolicited_valve_events[{i}]",
                    source)
    limits = section.get("limits") or {}
    _expect(limits, dict, "a JSON object of check: bound", "record.limits", source)
    for name, bound in limits.items():
        _expect(bound, number, "a number", f"record.limits.{name}", source)


def verify_files(folder: Path, report: dict[str, Any]) -> None:
    """Check every file ``report.json`` lists (size and sha256) against the folder.

    Raises:
        ConfigError: naming the file that is missing or is not the one the run wrote (a bus
            log or trace from another run, or one changed since): such a folder cannot be judged.
    """
    files = report.get("files")
    if files is None:
        return
    source = str(folder / REPORT_NAME)
    if not isinstance(files, dict):
        raise ConfigError("'files' is not a table of file name → digest", source=source)
    for name, expected in files.items():
        if not isinstance(expected, dict) or name != Path(name).name:
            raise ConfigError(f"'files.{name}' is not a digest of a file in the run folder",
                              source=source)
        path = folder / name
        if not path.is_file():
            raise ConfigError(f"{name} is missing: report.json lists it "
                              f"({expected.get('bytes')} bytes)", source=str(folder))
        try:
            actual = file_digest(path)
        except OSError as error:
            raise ConfigError(f"cannot read it: {error.strerror}", source=str(path)) from None
        if (actual["bytes"], actual["sha256"]) != (expected.get("bytes"), expected.get("sha256")):
            raise ConfigError(
                f"not the file this run wrote ({actual['bytes']} bytes, sha256 "
                f"{actual['sha256'][:16]}…; report.json recorded {expected.get('bytes')} bytes, "
                f"sha256 {str(expected.get('sha256'))[:16]}…): a file from another run, or "
                "changed since; this folder cannot be judged", source=str(path))


def _codec_of(report: dict | None) -> Codec | None:
    """The codec of the DBC and mapping a run spoke (``report.json``'s ``protocol``), None for
    a report from before the protocol was recorded (the repository's own DBC).

    Raises:
        ConfigError: the files it names are no longer there: judging its bus log through the
            default DBC would find none of its frames and pass on nothing.
    """
    protocol = (report or {}).get("protocol")
    if not isinstance(protocol, dict):
        return None
    dbc, mapping = protocol.get("dbc"), protocol.get("mapping")
    if not (isinstance(dbc, str) and isinstance(mapping, str)):
        return None
    missing = [p for p in (dbc, mapping) if not Path(p).is_file()]
    if missing:
        raise ConfigError(
            f"the run spoke {dbc} through {mapping}, and {' and '.join(missing)} is no longer "
            "there: give the files with --dbc FILE --mapping FILE", source="report.json",
            field="protocol")
    return load_codec(dbc, mapping)


def _reply_contract(report: dict | None, codec: Codec | None) -> str:
    """What controller.failures needs under the event contract (no reply owed): the contract
    the run spoke, as its ``report.json`` recorded it, where it did (the mapping file it names
    may have been edited since); else the codec's (the files given, or the repository's).

    Raises:
        ConfigError: naming ``report.json``'s field, for a contract that is none.
    """
    from hil.protocol.mapping import REPLY_CONTRACTS

    protocol = (report or {}).get("protocol")
    recorded = protocol.get("reply_contract") if isinstance(protocol, dict) else None
    if recorded is None:
        return (codec or load_codec()).reply_contract
    if recorded not in REPLY_CONTRACTS:
        raise ConfigError(f"expected one of {', '.join(REPLY_CONTRACTS)}, got {recorded!r}",
                          source="report.json", field="protocol.reply_contract")
    return str(recorded)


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
        if report_path.exists():
            # A run writes its trace from the start (a killed run's is short, never absent):
            # judged as a bare bus log it would take today's limits and protocol and lose the
            # report's own verdict, an incomplete run's included.
            raise ConfigError(f"{TRACE_NAME} is missing beside {REPORT_NAME}: not the run "
                              "folder it was (judge its bus log on its own by naming the file)",
                              source=str(folder))
        if log is not None:
            return load_bus_log(log, codec)
        raise ConfigError(f"no {TRACE_NAME} and no bus log here: not a run folder",
                          source=str(folder))
    notes: list[str] = []
    report = _read_report(report_path) if report_path.exists() else None
    incomplete = (report or {}).get("verdict") == INCOMPLETE
    if incomplete:
        notes.append(f"the run did not finish: {REPORT_NAME} is the one written when it "
                     "started (it was killed, or is still running); judged on what it recorded")
    if report is not None and not incomplete:
        verify_files(folder, report)
    named = ((report or {}).get("bus") or {}).get("log")
    if named and (folder / named).is_file():
        log = folder / named  # the report says which log is the run's
    section = (report or {}).get("record")
    if codec is None:
        codec = _codec_of(report)
    rows = read_trace(trace)
    if not rows and not incomplete:  # a run killed before its first sample is incomplete
        raise ConfigError("holds no sample (only its header); expected at least one row",
                          source=str(trace))
    period = _period(rows)
    if section is None:
        notes.append(("the run's end never wrote " if incomplete else f"no {REPORT_NAME} with ")
                     + "a 'record' section: the cylinder's air and the counter mismatches are "
                     "unknown (gas checks are not meaningful, counter mismatches counted as 0"
                     + (")" if incomplete else ", default limits)"))
        clock = (report or {}).get("clock")
        section = {"clock": clock if clock in ("fast", "realtime") else "realtime",
                   "sample_period_s": period,
                   "duration_s": rows[-1].t_s + period if rows else 0.0,
                   "initial_cylinder_air_kg": math.nan, "final_cylinder_air_kg": math.nan,
                   "initial_buoyancy_lbf": math.nan, "counter_mismatches": 0, "limits": {}}
    try:
        builder = RecordBuilder(section["clock"], float(section["sample_period_s"]),
                                _nan_if_none(section["initial_cylinder_air_kg"]),
                                _nan_if_none(section["initial_buoyancy_lbf"]))
        builder.final_cylinder_air_kg = _nan_if_none(section["final_cylinder_air_kg"])
        builder.counter_mismatches = int(section["counter_mismatches"])
        # Absent from a report written before they were counted: unknown, not 0.
        builder.foreign_frames = _counts_or_none(section.get("foreign_frames"))
        builder.unsolicited_commands = _counts_or_none(section.get("unsolicited_commands"))
        builder.unsolicited_events = [int(i) for i in
                                      section.get("unsolicited_valve_events") or []]
        builder.controller_failures = [
            (float(f["t_s"]), str(f["how"]))
            for f in (report or {}).get("controller_failures", [])]
        builder.faults = faults_from_report((report or {}).get("faults") or [],
                                            str(report_path))
        duration_s = float(section["duration_s"])
        closes = section.get("watchdog_close_t_s")
        if closes is not None:
            closes = [float(t) for t in closes]
        gap = section.get("loadcell_gap")
        if gap is not None:
            builder.loadcell_gap_max_s = float(gap["max_s"])
            builder.loadcell_gap_at_s = float(gap["at_s"])
            builder.loadcell_gaps = [(float(t), float(g)) for t, g in gap["long"]]
    except (KeyError, TypeError, ValueError) as error:
        raise ConfigError(
            f"the 'record' section is not one hil run writes ({type(error).__name__}: "
            f"{error}); expected the keys of docs/report.md", source=str(report_path)) from None
    builder.extend(rows)
    unknown = [name for name, counts in (("bus.foreign_frames", builder.foreign_frames),
                                         ("bus.unsolicited_commands",
                                          builder.unsolicited_commands)) if counts is None]
    if unknown:
        notes.append(f"{' and '.join(unknown)} not judged: {REPORT_NAME} was written before "
                     "the bench counted foreign frames and unsolicited commands, so they are "
                     "unknown (not 0)")
    if log is not None:
        # A killed run's BLF was never closed: read what it flushed, the verdict is incomplete.
        builder.valve_events, builder.heartbeats = bus_events(log, codec, unclosed_ok=incomplete)
    else:
        notes.append("no bus log: valve events are taken from the trace's samples and there "
                     "are no heartbeats (timing.heartbeat_period_max_s fails)")
        builder.valve_events = _events_from_trace(rows)
    aborted = bool((report or {}).get("aborted", False))
    # A record shorter than its scenario cannot pass: what it lacks was never judged.
    scenario_s = (((report or {}).get("scenario") or {}).get("duration_s")
                  if incomplete else duration_s)
    if not aborted and isinstance(scenario_s, int | float) and scenario_s > 0:
        expected = round(scenario_s / builder.sample_period_s)
        if len(rows) < expected:
            if not incomplete:
                notes.append(f"{TRACE_NAME} has {len(rows)} samples where the scenario's "
                             f"{scenario_s:g} s need {expected}: the record is cut short")
            incomplete = True
    record = builder.build(None if incomplete else duration_s)
    # Absent from a report written before they were kept: unknown, not none.
    record.watchdog_close_t_s = None if closes is None else np.asarray(closes, dtype=float)
    record.reply_contract = _reply_contract(report, codec)
    not_judged = section.get("not_judged") if isinstance(section, dict) else None
    if isinstance(not_judged, dict):
        record.not_judged = {str(k): str(v) for k, v in not_judged.items()}
    return RecordedRun(
        source=folder, record=record,
        limits=dict(section.get("limits") or (report or {}).get("limits") or {}),
        rejected=dict(((report or {}).get("bus") or {}).get("rejected") or {}),
        # The run's own count: `hil check` of a run whose receiver dropped frames must not pass.
        receive_dropped=((report or {}).get("bus") or {}).get("receive_dropped"),
        aborted=aborted, incomplete=incomplete, report=report, bus_log=log,
        notes=notes)


def load_bus_log(path: str | Path, codec: Codec | None = None) -> RecordedRun:
    """What can be known from a bus log alone (no true force, no plant state)."""
    path = Path(path)
    observer = BusObserver(codec, clock="log", description=str(path))
    for msg in log_messages(path):
        observer.on_message_received(msg)
    observer.finish()
    if observer.frames == 0:
        raise ConfigError("holds no CAN frame; expected a bus log of a run", source=str(path))
    if not observer.builder.rows:
        raise ConfigError(
            f"holds {observer.frames} frames but no LoadCell frame after a Setpoint: nothing "
            "to judge; expected a bus log of a closed loop (the bench's LoadCell and Setpoint "
            "frames and the controller's ValveCmd)", source=str(path))
    notes = ["only a bus log: the true plant force and the cylinder's air are not on the bus, "
             "so the stability, gas and off-bottom checks are not judged"]
    if observer.before_setpoint:
        notes.append(f"{observer.before_setpoint} LoadCell frames came before the first "
                     "Setpoint and are not judged")
    if not observer.builder.rows:
        notes.append("no LoadCell frame with a known setpoint in this log")
    record = observer.record()
    unjudged = {}
    if simulated_time(record):
        why = ("a fast (simulated-time) run's log: every reply is stamped at the modelled "
               "latency (hil run --latency-ms), not when the controller answered; `hil check` "
               "on the run's folder gives the controller's own")
        unjudged["timing.response_latency_p99_ms"] = why
        notes.append("every reply is the same time after its LoadCell: " + why)
    return RecordedRun(source=path, record=record, rejected=dict(observer.rejected),
                       has_true_force=False, bus_log=path, notes=notes, unjudged=unjudged)


#: Reply latencies that all agree closer than this are simulated time: no controller that
#: computes its answer (and no adapter that timestamps it) repeats itself to 100 ns over a run.
SIMULATED_JITTER_S = 1e-7


def simulated_time(record: RunRecord) -> bool:
    """Whether a record seen from the bus came from a fast run's log (simulated time): its
    reply latencies, at least ten of them, are all the same to float precision (the modelled
    latency; a real-time run's log holds the replies as they came)."""
    latency = record.latency_s[np.isfinite(record.latency_s)]
    return latency.size >= 10 and float(np.ptp(latency)) < SIMULATED_JITTER_S


def load(path: str | Path, codec: Codec | None = None) -> RecordedRun:
    """A run folder (:func:`load_run`) or a bus log (:func:`load_bus_log`)."""
    path = Path(path)
    return load_run(path, codec) if path.is_dir() else load_bus_log(path, codec)


def _counts_or_none(value: Any) -> dict[str, int] | None:
    return None if value is None else {str(k): int(v) for k, v in value.items()}


def _nan_if_none(value: float | None) -> float:
    return math.nan if value is None else float(value)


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
