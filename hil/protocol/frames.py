"""The bench's typed frames: one frozen dataclass per role, lbf at this edge, whatever the DBC.

Field names are ``fixtures/vbs.dbc``'s signal names in snake case (``Force_lbf`` ->
``force_lbf``); another DBC's messages and signals play these roles through a mapping
(:mod:`hil.protocol.mapping`). The integrity bytes have no field: the codec fills and checks
them. A role the mapping leaves out decodes as None (a counter, the deadband, the valve mode),
NaN (the estimate) or the field's default, and is left out when encoding.
"""

from __future__ import annotations

import math
from dataclasses import MISSING, dataclass, fields
from enum import IntEnum


class SetpointMode(IntEnum):
    """``Setpoint.Mode``: what the mission asks of the controller."""

    HOLD = 0  # both valves closed
    REGULATE = 1  # bang-bang on the estimate


class ValveMode(IntEnum):
    """``ValveCmd.Mode``: why the valves are as commanded."""

    HOLD = 0
    REGULATE = 1
    WATCHDOG = 2
    FAULT = 3


class ControllerState(IntEnum):
    """``ControllerStatus.State``."""

    INIT = 0
    RUN = 1
    WATCHDOG = 2
    FAULT = 3


def _quick_init(cls: type) -> type:
    """Give a frozen, slotted dataclass an ``__init__`` that stores each field through its
    slot's descriptor, the same signature and defaults as the one dataclass wrote.

    Dataclass' frozen ``__init__`` stores each field with ``object.__setattr__(self, name,
    value)``, a global, an attribute and a name lookup per field; a slot's descriptor
    ``__set__`` bound once does the same store for 40 % less of the constructor's time
    (``bench/bench_codec.py``), and every sample builds two frames. Immutability, equality,
    hashing, ``repr``, ``fields`` and ``replace`` are dataclass' own, untouched."""
    if "__post_init__" in cls.__dict__:
        return cls  # dataclass' own __init__ calls it; this one would skip its checks
    names = [f.name for f in fields(cls)]
    namespace: dict[str, object] = {}
    params = []
    for i, f in enumerate(fields(cls)):
        if f.default_factory is not MISSING:  # pragma: no cover - no frame has one
            return cls
        if f.default is MISSING:
            params.append(f.name)
        else:
            namespace[f"_d{i}"] = f.default
            params.append(f"{f.name}=_d{i}")
        namespace[f"_s{i}"] = getattr(cls, f.name).__set__
    body = "".join(f"    _s{i}(self, {name})\n" for i, name in enumerate(names))
    exec(f"def __init__(self, {', '.join(params)}):\n{body}", namespace)
    init = namespace["__init__"]
    init.__qualname__ = f"{cls.__qualname__}.__init__"
    init.__module__ = cls.__module__
    init.__annotations__ = dict(cls.__init__.__annotations__)
    init.__doc__ = cls.__init__.__doc__
    cls.__init__ = init
    return cls


@_quick_init
@dataclass(frozen=True, slots=True)
class Setpoint:
    """Mission -> controller (0x080, every 1000 ms and on change)."""

    setpoint_lbf: float
    deadband_lbf: float | None  # None: the mapping has no deadband (the controller keeps its own)
    mode: SetpointMode = SetpointMode.REGULATE
    counter: int = 0


@_quick_init
@dataclass(frozen=True, slots=True)
class LoadCell:
    """Bench -> controller (0x100, every 100 ms): one load-cell sample."""

    force_lbf: float
    counter: int | None  # None: the mapping has no counter
    saturated: bool = False
    sensor_fault: bool = False
    motors_running: bool = False


@_quick_init
@dataclass(frozen=True, slots=True)
class ValveCmd:
    """Controller -> bench (0x101): the answer to one accepted LoadCell frame."""

    fill: bool
    vent: bool
    mode: ValveMode | None = None  # None: the mapping has no mode signal
    echo_counter: int | None = None  # None: the controller echoes no counter
    estimate_lbf: float = math.nan  # NaN: the controller reports no estimate


@_quick_init
@dataclass(frozen=True, slots=True)
class ControllerStatus:
    """Controller -> bench (0x700): the heartbeat, with fault bits and rejected-frame counters."""

    state: ControllerState
    watchdog_tripped: bool = False
    setpoint_missing: bool = False
    sensor_fault: bool = False
    rejected_crc: int = 0
    rejected_length: int = 0
    rejected_counter: int = 0
    rejected_unknown: int = 0
    rejected_range: int = 0
    counter: int = 0


Frame = Setpoint | LoadCell | ValveCmd | ControllerStatus

#: Frame class -> DBC message name.
FRAME_TYPES: dict[type, str] = {
    Setpoint: "Setpoint",
    LoadCell: "LoadCell",
    ValveCmd: "ValveCmd",
    ControllerStatus: "ControllerStatus",
}

#: (message name, signal name) -> the IntEnum that mirrors its VAL_ table.
ENUMS: dict[tuple[str, str], type[IntEnum]] = {
    ("Setpoint", "Mode"): SetpointMode,
    ("ValveCmd", "Mode"): ValveMode,
    ("ControllerStatus", "State"): ControllerState,
}
