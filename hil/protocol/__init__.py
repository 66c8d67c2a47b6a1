"""The CAN protocol of the VBS: a DBC read with cantools, a mapping of the bench's roles, typed
frames, integrity checks.

No bus, no CLI: this package only turns typed frames into ``can.Message`` objects and back.
Everything on the bus (bench, firmware stub, tests, docs) reads the DBC through
:func:`load_codec`: by default ``fixtures/vbs.dbc`` through ``fixtures/vbs.toml``, or a
controller's own DBC through its mapping (:mod:`hil.protocol.mapping`); ``docs/protocol.md``
describes the frames and every mapping key.

Sign convention (stated once, here and in ``docs/protocol.md``): forces are the seabed reaction
force in lbf; ``error = estimate - setpoint``. A reaction force above the band (vehicle too heavy)
opens **Fill** (air in, more buoyancy, lower reaction force); below the band (too light) opens
**Vent**. Inside ``setpoint ± deadband`` both valves are closed, and they are never open together.

In ``fixtures/vbs.dbc`` every frame is a standard 11-bit ID with 8 data bytes; byte 7 is
CRC-8/SAE-J1850 (poly 0x1D, init 0xFF, xorout 0xFF, not reflected) over the ID low byte, the ID
high byte and data bytes 0-6. Other schemes: :mod:`hil.protocol.integrity`.
"""

from hil.protocol.codec import KINDS, Codec, FrameError, load_codec
from hil.protocol.crc import crc8_sae_j1850, frame_crc
from hil.protocol.frames import (
    ControllerState,
    ControllerStatus,
    Frame,
    LoadCell,
    Setpoint,
    SetpointMode,
    ValveCmd,
    ValveMode,
)
from hil.protocol.timing import HEARTBEAT_S, WATCHDOG_S

__all__ = [
    "HEARTBEAT_S",
    "KINDS",
    "WATCHDOG_S",
    "Codec",
    "ControllerState",
    "ControllerStatus",
    "Frame",
    "FrameError",
    "LoadCell",
    "Setpoint",
    "SetpointMode",
    "ValveCmd",
    "ValveMode",
    "crc8_sae_j1850",
    "frame_crc",
    "load_codec",
]
