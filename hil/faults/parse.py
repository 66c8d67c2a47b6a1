"""Fault specifications from users, into validated :class:`FaultWindow` s.

Three ways in, one validation: a scenario's ``[[faults]]`` tables, the command line's
``KIND@START[+DURATION][:key=value,...]`` and the pytest plugin's strings. Every mistake is a
:class:`~hil.errors.ConfigError` naming where it came from and what is allowed, found before a
bus opens.
"""

from __future__ import annotations

import difflib
import math
import re
from collections.abc import Iterable, Mapping
from typing import Any

from hil.errors import ConfigError
from hil.faults.catalogue import FaultKind, catalogue
from hil.faults.schedule import FaultSchedule, FaultWindow
from hil.protocol.timing import WATCHDOG_S

_SPEC = re.compile(r"^(?P<kind>[a-z_]+\.[a-z_]+)@(?P<start>[^+:]+)(?:\+(?P<dur>[^:]+))?"
                   r"(?::(?P<params>.*))?$")
_TABLE_KEYS = ("kind", "at_s", "duration_s")


def _kind(name: str, where: str | None) -> FaultKind:
    kinds = catalogue()
    if name not in kinds:
        close = difflib.get_close_matches(name, kinds, n=3)
        hint = f"; did you mean {', '.join(close)}?" if close else ""
        raise ConfigError(f"unknown fault kind {name!r}{hint} (`hil faults` lists all "
                          f"{len(kinds)})", source=where, field="kind")
    return kinds[name]


def _number(text: Any, what: str, where: str | None) -> float:
    if isinstance(text, bool):
        raise ConfigError(f"expected a number, got {text!r}", source=where, field=what)
    try:
        value = float(text)
    except (TypeError, ValueError):
        raise ConfigError(f"expected a number, got {text!r}", source=where, field=what) from None
    if not math.isfinite(value):
        raise ConfigError(f"expected a finite number, got {text!r}", source=where, field=what)
    return value


def make_window(kind_name: str, start_s: Any, duration_s: Any, params: Mapping[str, Any],
                where: str | None = None) -> FaultWindow:
    """One validated window; ``params`` by name, the kind's defaults filled in."""
    kind = _kind(kind_name, where)
    start = _number(start_s, "at_s", where)
    if start < 0:
        raise ConfigError(f"expected at_s >= 0, got {start:g}", source=where, field="at_s")
    end = None
    if duration_s is not None:
        duration = _number(duration_s, "duration_s", where)
        if duration <= 0:
            raise ConfigError(f"expected duration_s > 0, got {duration:g}", source=where,
                              field="duration_s")
        end = start + duration
    values = kind.defaults()
    for key, raw in params.items():
        param = kind.param(key)
        if param is None:
            takes = ", ".join(p.name for p in kind.params) or "no parameters"
            raise ConfigError(f"{kind.name} does not take {key!r}; it takes {takes}",
                              source=where, field=key)
        value = _number(raw, key, where)
        why = param.check(value)
        if why:
            raise ConfigError(why, source=where, field=key)
        values[key] = value
    return FaultWindow(kind.name, start, end, values)


def parse_fault(text: str, where: str | None = None) -> FaultWindow:
    """``KIND@START[+DURATION][:key=value,...]``, e.g. ``sensor.offset@60+30:offset_lbf=8``."""
    where = where or f"--fault {text}"
    match = _SPEC.match(text.strip())
    if not match:
        raise ConfigError("expected KIND@START[+DURATION][:key=value,...], e.g. "
                          "bus.silence@100+3 or sensor.offset@60+30:offset_lbf=8", source=where)
    params: dict[str, str] = {}
    if match["params"]:
        for item in match["params"].split(","):
            key, sep, value = item.partition("=")
            if not sep or not key.strip():
                raise ConfigError(f"expected key=value, got {item!r}", source=where)
            params[key.strip()] = value.strip()
    return make_window(match["kind"], match["start"], match["dur"], params, where)


def faults_from_tables(tables: Any, source: str | None = None) -> tuple[FaultWindow, ...]:
    """A scenario's ``[[faults]]`` array of tables."""
    if not isinstance(tables, list):
        raise ConfigError("expected an array of tables ([[faults]])", source=source,
                          field="faults")
    windows = []
    for i, table in enumerate(tables):
        where = f"{source}: faults[{i}]" if source else f"faults[{i}]"
        if not isinstance(table, dict):
            raise ConfigError(f"expected a table, got {table!r}", source=where)
        if "kind" not in table or "at_s" not in table:
            raise ConfigError("a fault needs kind and at_s", source=where)
        params = {k: v for k, v in table.items() if k not in _TABLE_KEYS}
        windows.append(make_window(str(table["kind"]), table["at_s"],
                                   table.get("duration_s"), params, where))
    return tuple(windows)


#: The longest ``bus.delay`` a fast run plays, overlapping delays added (see :func:`check_fits`):
#: with the bench's wait for a reply that does not come (``REPLY_TIMEOUT_S``, half the
#: watchdog) it stays under ``timing.loadcell_gap_max_s``'s limit.
FAST_DELAY_MAX_S = 0.1


def _delay_at(schedule: Iterable[FaultWindow], window: FaultWindow) -> float:
    """Seconds of delay ``window`` plays at its worst: its own and every overlapping one's."""
    def overlaps(other: FaultWindow) -> bool:
        end = math.inf if window.end_s is None else window.end_s
        other_end = math.inf if other.end_s is None else other.end_s
        return other.start_s < end and window.start_s < other_end

    return sum(w.params["delay_ms"] for w in schedule
               if w.kind == "bus.delay" and overlaps(w)) / 1e3


def check_fits(schedule: FaultSchedule | Iterable[FaultWindow], duration_s: float,
               *, fast: bool = True) -> None:
    """Refuse a window that begins after the run ends, a real-time-only kind in a fast run, or a
    delay a fast run cannot play."""
    schedule = tuple(schedule)
    for window in schedule:
        if window.start_s >= duration_s:
            raise ConfigError(f"starts at {window.start_s:g} s, but the run lasts "
                              f"{duration_s:g} s", source=f"fault {window.spec()}",
                              field="at_s")
        if fast and catalogue()[window.kind].realtime_only:
            raise ConfigError("can only be played in real time (drop --fast)",
                              source=f"fault {window.spec()}")
        if fast and window.kind == "bus.delay" and _delay_at(schedule, window) > FAST_DELAY_MAX_S:
            # --fast holds each LoadCell for the delay in wall clock before it goes: a stream
            # delayed as a whole on a real bus becomes a silence before every frame, which a
            # controller's watchdog would close the valves for, frame after frame.
            raise ConfigError(
                f"a delay over {FAST_DELAY_MAX_S * 1e3:g} ms (this window's with every delay "
                "overlapping it) cannot be played in --fast, where "
                "each LoadCell waits out the delay before it goes and the controller's watchdog "
                f"({WATCHDOG_S:g} s) would take it for a lost sensor every frame; drop --fast "
                "(real time delays the stream on the wire)", source=f"fault {window.spec()}",
                field="delay_ms")


def faults_from_report(items: Any, source: str | None = None) -> tuple[FaultWindow, ...]:
    """``report.json``'s ``faults`` (:meth:`FaultWindow.as_dict` each) back into windows."""
    if not isinstance(items, list):
        raise ConfigError("expected a list of faults", source=source, field="faults")
    windows = []
    for i, item in enumerate(items):
        where = f"{source}: faults[{i}]" if source else f"faults[{i}]"
        if not isinstance(item, dict) or "kind" not in item or "start_s" not in item:
            raise ConfigError("expected an object with kind, start_s, end_s and params",
                              source=where)
        start, end = item["start_s"], item.get("end_s")
        duration = None if end is None else _number(end, "end_s", where) - _number(
            start, "start_s", where)
        params = item.get("params") or {}
        if not isinstance(params, dict):
            raise ConfigError("expected an object of parameters", source=where, field="params")
        windows.append(make_window(str(item["kind"]), start, duration, params, where))
    return tuple(windows)
