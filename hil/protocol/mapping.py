"""The mapping: which of a user's DBC messages and signals play the bench's roles (a TOML file).

The bench speaks four frames (:mod:`hil.protocol.frames`): ``LoadCell`` (bench → controller),
``ValveCmd`` (controller → bench), ``Setpoint`` (mission → controller, optional) and
``ControllerStatus`` (the heartbeat, optional). A mapping file names, for each, the user's
message and the signal of each role; ``fixtures/vbs.toml`` is the mapping of
``fixtures/vbs.dbc`` and the default. ``docs/protocol.md`` ("Your own DBC") documents every key:

.. code-block:: toml

    [contract]
    reply = "echo"            # echo | any | event

    [integrity]               # the default of every message; [loadcell.integrity] overrides it
    scheme = "crc8-sae-j1850" # none | crc8-sae-j1850 | crc | e2e-p1 | e2e-p2
    signal = "CRC"

    [loadcell]
    message = "LoadCell"
    force = "Force_lbf"       # required; unit from the DBC: lbf (or empty) or N
    counter = "Counter"       # optional, as every role but force, fill/vent and setpoint
    saturated = "Saturated"
    sensor_fault = "SensorFault"
    motors_running = "MotorsRunning"

    [valve]
    message = "ValveCmd"
    fill = "Fill"             # or: command = "Valve" with [valve.command_values]
    vent = "Vent"
    mode = "Mode"
    echo_counter = "EchoCounter"
    estimate = "Estimate_lbf"

Validation is against the DBC as cantools reads it: a missing message or signal is a
:class:`~hil.errors.ConfigError` naming the mapping file, the key and what the DBC has.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from enum import IntEnum
from pathlib import Path
from typing import Any

import cantools

from hil.errors import ConfigError
from hil.files import read_text
from hil.protocol import integrity
from hil.protocol.frames import (
    ControllerState,
    ControllerStatus,
    LoadCell,
    Setpoint,
    SetpointMode,
    ValveCmd,
    ValveMode,
)
from hil.units import NEWTONS_PER_LBF

#: The reply contracts a mapping may choose (``[contract] reply``).
REPLY_CONTRACTS = ("echo", "any", "event")

#: Role kinds: how a signal's value becomes a frame field.
FORCE, BOOL, INT, COUNTER, ENUM = "force", "bool", "int", "counter", "enum"

#: Physical units a force signal may carry, and lbf per unit.
FORCE_UNITS = {"": 1.0, "lbf": 1.0, "N": 1.0 / NEWTONS_PER_LBF, "kN": 1000.0 / NEWTONS_PER_LBF}


@dataclass(frozen=True)
class Role:
    """One role of a frame: its key in the mapping, the frame field, its kind and enum."""

    key: str
    field: str
    kind: str
    enum: type[IntEnum] | None = None
    required: bool = False


@dataclass(frozen=True)
class Group:
    """A mapping table (``[loadcell]``): the frame it maps and its roles."""

    table: str
    frame: type
    roles: tuple[Role, ...]
    optional: bool


GROUPS: tuple[Group, ...] = (
    Group("loadcell", LoadCell, (
        Role("force", "force_lbf", FORCE, required=True),
        Role("counter", "counter", COUNTER),
        Role("saturated", "saturated", BOOL),
        Role("sensor_fault", "sensor_fault", BOOL),
        Role("motors_running", "motors_running", BOOL),
    ), optional=False),
    Group("valve", ValveCmd, (
        Role("fill", "fill", BOOL),
        Role("vent", "vent", BOOL),
        Role("mode", "mode", ENUM, ValveMode),
        Role("echo_counter", "echo_counter", COUNTER),
        Role("estimate", "estimate_lbf", FORCE),
    ), optional=False),
    Group("setpoint", Setpoint, (
        Role("setpoint", "setpoint_lbf", FORCE, required=True),
        Role("deadband", "deadband_lbf", FORCE),
        Role("mode", "mode", ENUM, SetpointMode),
        Role("counter", "counter", COUNTER),
    ), optional=True),
    Group("status", ControllerStatus, (
        Role("state", "state", ENUM, ControllerState),
        Role("watchdog_tripped", "watchdog_tripped", BOOL),
        Role("setpoint_missing", "setpoint_missing", BOOL),
        Role("sensor_fault", "sensor_fault", BOOL),
        Role("rejected_crc", "rejected_crc", INT),
        Role("rejected_length", "rejected_length", INT),
        Role("rejected_counter", "rejected_counter", INT),
        Role("rejected_unknown", "rejected_unknown", INT),
        Role("rejected_range", "rejected_range", INT),
        Role("counter", "counter", COUNTER),
    ), optional=True),
)
_GROUP_KEYS = {"message", "integrity", "command", "command_values", "mode_values",
               "state_values"}
_VALVE_STATES = ("closed", "fill", "vent", "both")


@dataclass(frozen=True)
class BoundRole:
    """A role bound to a signal of the user's message."""

    role: Role
    signal: Any  # cantools Signal
    #: enum roles: member -> raw value; the valve command: (fill, vent) -> raw value.
    values: dict[Any, int] | None = None
    lbf_per_unit: float = 1.0


@dataclass(frozen=True)
class MessageMap:
    """One frame mapped onto one DBC message."""

    group: Group
    message: Any  # cantools Message
    roles: tuple[BoundRole, ...]
    scheme: integrity.Scheme
    #: signals the scheme owns (the CRC, an E2E counter without a role), set by the codec
    scheme_signals: tuple[str, ...]
    #: the valve command as one enum signal, (fill, vent) -> raw, if the mapping says so
    command: BoundRole | None = None

    @property
    def frame(self) -> type:
        return self.group.frame


@dataclass(frozen=True)
class ProtocolMap:
    """A whole mapping, validated against its DBC."""

    path: Path | None
    dbc_path: Path
    reply: str
    messages: dict[type, MessageMap] = field(default_factory=dict)

    def has(self, frame: type, field_name: str | None = None) -> bool:
        """Whether ``frame`` is mapped (and, with ``field_name``, that role of it)."""
        mm = self.messages.get(frame)
        if mm is None or field_name is None:
            return mm is not None
        if field_name in ("fill", "vent") and mm.command is not None:
            return True
        return any(b.role.field == field_name for b in mm.roles)


def _fail(source: Path | None, key: str, message: str) -> ConfigError:
    return ConfigError(message, source=str(source) if source else None, field=key)


def _messages_listing(db) -> str:
    out = []
    for m in db.messages:
        ident = f"0x{m.frame_id:08X}" if m.is_extended_frame else f"0x{m.frame_id:03X}"
        out.append(f"{m.name} ({ident})")
    return ", ".join(out)


def _signal(message, name: Any, source: Path | None, key: str):
    if not isinstance(name, str):
        raise _fail(source, key, f"expected a signal name (a string), got {name!r}")
    for signal in message.signals:
        if signal.name == name:
            return signal
    raise _fail(source, key, f"no signal {name!r} in message {message.name}; it has: "
                f"{', '.join(s.name for s in message.signals)}")


def _raw_of(signal, value: Any, source: Path | None, key: str) -> int:
    """A value-table entry by name or number, as the signal's raw value."""
    choices = {str(v): int(k) for k, v in (signal.choices or {}).items()}
    if isinstance(value, str):
        if value not in choices:
            raise _fail(source, key, f"{value!r} is not in the value table of {signal.name}; "
                        f"it has: {', '.join(choices) or 'no value table'}")
        return choices[value]
    if isinstance(value, int) and not isinstance(value, bool):
        return value
    raise _fail(source, key, f"expected a value-table name or a number, got {value!r}")


def _bind_role(role: Role, signal, message, table: dict, source, where: str) -> BoundRole:
    if signal.is_float and role.kind != FORCE:
        raise _fail(source, where, f"signal {signal.name} is a float; {role.key} needs an "
                    "integer signal")
    if role.kind in (BOOL, INT, COUNTER, ENUM) and (signal.scale != 1 or signal.offset != 0):
        raise _fail(source, where, f"signal {signal.name} is scaled ({signal.scale:g}, "
                    f"{signal.offset:g}); {role.key} needs raw integer values")
    if role.kind == COUNTER and signal.is_signed:
        raise _fail(source, where, f"counter signal {signal.name} must be unsigned")
    if role.kind == FORCE:
        unit = (signal.unit or "").strip()
        if unit not in FORCE_UNITS:
            raise _fail(source, where, f"signal {signal.name} is in {unit!r}; a force signal "
                        f"must be in {', '.join(u for u in FORCE_UNITS if u)} (or no unit: lbf)")
        return BoundRole(role, signal, lbf_per_unit=FORCE_UNITS[unit])
    if role.kind == ENUM:
        values_key = "state_values" if role.key == "state" else "mode_values"
        given = table.get(values_key)
        values: dict[Any, int] = {}
        if given is not None:
            if not isinstance(given, dict):
                raise _fail(source, f"{where.rpartition('.')[0]}.{values_key}",
                            "expected a table of member = value")
            for name, value in given.items():
                try:
                    member = role.enum[name]
                except KeyError:
                    raise _fail(source, f"{where.rpartition('.')[0]}.{values_key}.{name}",
                                f"no such {role.enum.__name__}; expected one of "
                                f"{', '.join(m.name for m in role.enum)}") from None
                values[member] = _raw_of(signal, value, source,
                                         f"{where.rpartition('.')[0]}.{values_key}.{name}")
        else:
            choices = {str(v): int(k) for k, v in (signal.choices or {}).items()}
            values = {m: choices[m.name] for m in role.enum if m.name in choices}
            if not values:
                raise _fail(source, where, f"the value table of {signal.name} "
                            f"({', '.join(choices) or 'none'}) names none of "
                            f"{', '.join(m.name for m in role.enum)}; map them in "
                            f"[{where.rpartition('.')[0]}.{values_key}]")
        return BoundRole(role, signal, values)
    return BoundRole(role, signal)


def _scheme(spec: Any, message, source, where: str, roles: dict[str, BoundRole]
            ) -> tuple[integrity.Scheme, tuple[str, ...]]:
    if spec is None:
        spec = {"scheme": "none"}
    if not isinstance(spec, dict):
        raise _fail(source, where, "expected a table")
    spec = dict(spec)
    name = spec.pop("scheme", None)
    if name not in integrity.SCHEMES:
        raise _fail(source, f"{where}.scheme",
                    f"expected one of {', '.join(integrity.SCHEMES)}, got {name!r}")
    if name == "none":
        if spec:
            raise _fail(source, where, f"scheme none takes no keys, got {', '.join(spec)}")
        return integrity.Scheme(), ()
    signal_name = spec.pop("signal", "CRC")
    crc_signal = _signal(message, signal_name, source, f"{where}.signal")
    try:
        fld = integrity.Field.of_signal(crc_signal.start, crc_signal.length,
                                        crc_signal.byte_order == "big_endian",
                                        f"signal {crc_signal.name}")
    except ValueError as error:
        raise _fail(source, f"{where}.signal", str(error)) from None
    owned = [crc_signal.name]
    length = message.length
    try:
        if name in ("crc8-sae-j1850", "crc"):
            if name == "crc8-sae-j1850":
                model, label, id_default = integrity.SAE_J1850, "CRC-8/SAE-J1850", "le16"
            else:
                preset = spec.pop("preset", None)
                if preset is not None:
                    if preset.lower() not in integrity.PRESETS:
                        raise _fail(source, f"{where}.preset", f"expected one of "
                                    f"{', '.join(integrity.PRESETS)}, got {preset!r}")
                    base = integrity.PRESETS[preset.lower()]
                    label = preset.upper()
                else:
                    base = None
                    label = "CRC"
                params = {}
                for key in ("width", "poly", "init", "xor_out", "reflect_in", "reflect_out"):
                    if key in spec:
                        params[key] = spec.pop(key)
                    elif base is not None:
                        params[key] = getattr(base, key)
                    elif key in ("reflect_in", "reflect_out"):
                        params[key] = False
                    else:
                        raise _fail(source, f"{where}.{key}", "missing (or give preset = ...)")
                model = integrity.CrcModel(**params)
                id_default = "none"
                if base is None:
                    label = (f"CRC-{model.width} (poly 0x{model.poly:X}, init 0x{model.init:X}, "
                             f"xor 0x{model.xor_out:X}"
                             + (", reflected" if model.reflect_in else "") + ")")
            if model.width != crc_signal.length:
                raise _fail(source, f"{where}.signal", f"signal {crc_signal.name} has "
                            f"{crc_signal.length} bits, the CRC {model.width}")
            covered = _byte_list(spec.pop("bytes", None), length, fld, source, f"{where}.bytes")
            id_layout = spec.pop("id", id_default)
            scheme: integrity.Scheme = integrity.CrcScheme(model, fld, covered, id_layout, label)
        else:
            counter_name = spec.pop("counter", None)
            if counter_name is None:
                counter_role = roles.get("counter")
                if counter_role is None:
                    raise _fail(source, f"{where}.counter",
                                "an E2E scheme needs its 4-bit counter signal")
                counter_signal = counter_role.signal
            else:
                counter_signal = _signal(message, counter_name, source, f"{where}.counter")
            if counter_signal.length != 4 or counter_signal.is_signed:
                raise _fail(source, f"{where}.counter", f"signal {counter_signal.name}: an E2E "
                            "counter is 4 unsigned bits")
            role_counter = roles.get("counter")
            own = None if role_counter and role_counter.signal is counter_signal else \
                counter_signal.name
            if own:
                owned.append(own)
            max_delta = spec.pop("max_delta_counter", 1)
            top = 13 if name == "e2e-p1" else 14  # a step of the whole modulus is a repeat
            if (not isinstance(max_delta, int) or isinstance(max_delta, bool)
                    or not 1 <= max_delta <= top):
                raise _fail(source, f"{where}.max_delta_counter",
                            f"expected a whole number of 1 to {top}, got {max_delta!r}")
            if name == "e2e-p1":
                scheme = integrity.E2EProfile1(
                    fld, length, int(spec.pop("data_id", 0)),
                    spec.pop("data_id_mode", "both"), counter_signal.name, max_delta)
            else:
                data_ids = spec.pop("data_ids", None)
                if data_ids is None:
                    raise _fail(source, f"{where}.data_ids", "missing: 16 Data IDs, one per "
                                "counter value")
                scheme = integrity.E2EProfile2(fld, length, list(data_ids), counter_signal.name,
                                               max_delta)
    except ValueError as error:
        if isinstance(error, ConfigError):
            raise
        raise _fail(source, where, str(error)) from None
    if spec:
        raise _fail(source, where, f"unknown key(s) {', '.join(sorted(spec))} for scheme {name}")
    return scheme, tuple(owned)


def _byte_list(value: Any, length: int, fld: integrity.Field, source, key: str) -> list[int]:
    if value is None:
        return [i for i in range(length) if i not in fld.byte_indices]
    out: list[int] = []
    parts = value.split(",") if isinstance(value, str) else value
    if not isinstance(parts, list | tuple):
        raise _fail(source, key, f"expected \"0-6\" or a list of byte indices, got {value!r}")
    for part in parts:
        if isinstance(part, int):
            out.append(part)
            continue
        low, _, high = str(part).strip().partition("-")
        try:
            out.extend(range(int(low), int(high or low) + 1))
        except ValueError:
            raise _fail(source, key, f"expected \"0-6\" or byte indices, got {value!r}") from None
    bad = [i for i in out if not 0 <= i < length or i in fld.byte_indices]
    if bad:
        raise _fail(source, key, f"bytes {bad} are outside the {length}-byte frame or the "
                    "CRC's own")
    return out


def _bind_group(group: Group, table: Any, db, source, default_integrity: Any) -> MessageMap:
    where = group.table
    if not isinstance(table, dict):
        raise _fail(source, where, "expected a table")
    unknown = set(table) - _GROUP_KEYS - {r.key for r in group.roles}
    if unknown:
        raise _fail(source, where, f"unknown key(s) {', '.join(sorted(unknown))}; a [{where}] "
                    f"table takes message, integrity and "
                    f"{', '.join(r.key for r in group.roles)}"
                    + (", command, command_values" if group.frame is ValveCmd else ""))
    name = table.get("message")
    if not isinstance(name, str):
        raise _fail(source, f"{where}.message", "missing: the DBC message of this frame")
    try:
        message = db.get_message_by_name(name)
    except KeyError:
        raise _fail(source, f"{where}.message", f"no message {name!r} in the DBC; it has: "
                    f"{_messages_listing(db)}") from None
    if message.is_container:
        raise _fail(source, f"{where}.message", f"{name} is an AUTOSAR container message")
    bound: dict[str, BoundRole] = {}
    used: dict[str, str] = {}
    for role in group.roles:
        if role.key not in table:
            if role.required:
                raise _fail(source, f"{where}.{role.key}", f"missing: the signal of {role.key} "
                            f"in {name}; it has: {', '.join(s.name for s in message.signals)}")
            continue
        key = f"{where}.{role.key}"
        signal = _signal(message, table[role.key], source, key)
        if signal.name in used:
            raise _fail(source, key, f"signal {signal.name} already plays {used[signal.name]}")
        used[signal.name] = role.key
        bound[role.key] = _bind_role(role, signal, message, table, source, key)
    command = None
    if group.frame is ValveCmd:
        has_pair = "fill" in bound or "vent" in bound
        if "command" in table:
            if has_pair:
                raise _fail(source, f"{where}.command",
                            "give either fill and vent or command, not both")
            signal = _signal(message, table["command"], source, f"{where}.command")
            values_table = table.get("command_values")
            if not isinstance(values_table, dict):
                raise _fail(source, f"{where}.command_values", "missing: closed, fill and vent "
                            f"as names of {signal.name}'s value table or numbers")
            pairs = {"closed": (False, False), "fill": (True, False), "vent": (False, True),
                     "both": (True, True)}
            values: dict[Any, int] = {}
            for state, value in values_table.items():
                if state not in _VALVE_STATES:
                    raise _fail(source, f"{where}.command_values.{state}",
                                f"expected one of {', '.join(_VALVE_STATES)}")
                values[pairs[state]] = _raw_of(signal, value, source,
                                               f"{where}.command_values.{state}")
            for state in ("closed", "fill", "vent"):
                if state not in values_table:
                    raise _fail(source, f"{where}.command_values.{state}", "missing")
            command = BoundRole(Role("command", "", ENUM), signal, values)
            used[signal.name] = "command"
        elif not ("fill" in bound and "vent" in bound):
            raise _fail(source, f"{where}.fill", "missing: fill and vent signals, or one "
                        "command signal with [valve.command_values]")
    scheme, owned = _scheme(table.get("integrity", default_integrity), message, source,
                            f"{where}.integrity", bound)
    clash = [s for s in owned if s in used]
    if clash and not (scheme.counter_signal in clash and len(clash) == 1
                      and bound.get("counter") is not None):
        raise _fail(source, f"{where}.integrity", f"signal {clash[0]} plays {used[clash[0]]} "
                    "and the integrity scheme's")
    return MessageMap(group, message, tuple(bound.values()), scheme, owned, command)


def parse_mapping(data: dict, db, *, source: Path | None, dbc_path: Path) -> ProtocolMap:
    """A mapping from TOML ``data``, validated against cantools database ``db``.

    Raises:
        ConfigError: naming ``source``, the key and what the DBC has.
    """
    known = {g.table for g in GROUPS} | {"integrity", "contract", "description"}
    unknown = set(data) - known
    if unknown:
        raise _fail(source, sorted(unknown)[0], f"unknown table; a mapping has "
                    f"{', '.join(sorted(known))}")
    contract = data.get("contract", {})
    if not isinstance(contract, dict):
        raise _fail(source, "contract", "expected a table")
    reply = contract.get("reply", "echo")
    if reply not in REPLY_CONTRACTS:
        raise _fail(source, "contract.reply",
                    f"expected one of {', '.join(REPLY_CONTRACTS)}, got {reply!r}")
    extra = set(contract) - {"reply"}
    if extra:
        raise _fail(source, f"contract.{sorted(extra)[0]}", "unknown key; [contract] has reply")
    messages: dict[type, MessageMap] = {}
    ids: dict[tuple[int, bool], str] = {}
    for group in GROUPS:
        if group.table not in data:
            if not group.optional:
                raise _fail(source, group.table, f"missing: the [{group.table}] table")
            continue
        mm = _bind_group(group, data[group.table], db, source, data.get("integrity"))
        key = (mm.message.frame_id, bool(mm.message.is_extended_frame))
        if key in ids:
            raise _fail(source, f"{group.table}.message", f"{mm.message.name} already plays "
                        f"[{ids[key]}]")
        ids[key] = group.table
        messages[group.frame] = mm
    valve = messages[ValveCmd]
    echoes = any(b.role.key == "echo_counter" for b in valve.roles)
    if echoes and not any(b.role.key == "counter" for b in messages[LoadCell].roles):
        raise _fail(source, "valve.echo_counter", "echoes a counter, but [loadcell] has none: "
                    "map [loadcell] counter")
    if reply == "echo" and not echoes:
        raise _fail(source, "contract.reply", "reply = \"echo\" needs [valve] echo_counter; "
                    "a controller that echoes no counter: reply = \"any\" or \"event\"")
    return ProtocolMap(source, dbc_path, reply, messages)


def load_mapping(path: str | Path, db, *, dbc_path: Path) -> ProtocolMap:
    """Read and validate a mapping file (see the module doc)."""
    path = Path(path)
    text = read_text(path, "a TOML mapping file")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise _fail(path, None, f"not valid TOML: {error}") from None
    return parse_mapping(data, db, source=path, dbc_path=dbc_path)


def counter_modulus(signal, scheme: integrity.Scheme) -> int:
    """How many values a counter signal takes: the E2E scheme's if it owns it, else the DBC's
    unsigned range (``[0|14]`` on 4 bits: 15)."""
    if scheme.counter_modulus is not None and scheme.counter_signal == signal.name:
        return scheme.counter_modulus
    top = (1 << signal.length) - 1
    if signal.maximum is not None and math.isfinite(signal.maximum):
        top = min(top, int(signal.maximum))
    return top + 1


def is_fast(message: cantools.database.can.Message) -> bool:
    """Whether the hand-written packer handles ``message``: Intel integer signals, not
    multiplexed (the rest goes through cantools)."""
    return not message.is_multiplexed() and all(
        s.byte_order == "little_endian" and not s.is_float for s in message.signals)
