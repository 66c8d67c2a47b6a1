"""The typed frames of ``fixtures/vbs.dbc``: one frozen dataclass per message, lbf at this edge.

Field names are the DBC signal names in snake case (``Force_lbf`` -> ``force_lbf``,
``MotorsRunning`` -> ``motors_running``); the CRC signal has no field because the codec fills and
checks it. :func:`hil.protocol.load_codec` checks at load time that every field has its signal,
every signal (but CRC) its field, and every enum its value table, so the DBC stays the single
source of truth and a mismatch fails at start-up, not in the middle of a run.
"""

from __future__ import annotations

from dataclasses import dataclass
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


@dataclass(frozen=True, slots=True)
class Setpoint:
    """Mission -> controller (0x080, every 1000 ms and on change)."""

    setpoint_lbf: float
    deadband_lbf: float
    mode: SetpointMode = SetpointMode.REGULATE
    counter: int = 0


@dataclass(frozen=True, slots=True)
class LoadCell:
    """Bench -> controller (0x100, every 100 ms): one load-cell sample."""

    force_lbf: float
    counter: int
    saturated: bool = False
    sensor_fault: bool = False
    motors_running: bool = False


@dataclass(frozen=True, slots=True)
class ValveCmd:
    """Controller -> bench (0x101): the answer to one accepted LoadCell frame."""

    fill: bool
    vent: bool
    mode: ValveMode
    echo_counter: int
    estimate_lbf: float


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
