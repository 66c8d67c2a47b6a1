"""Controllers for the fault tests: real CAN nodes on a virtual bus, speaking the DBC, that
regulate like the stub (bang-bang on a moving average) but differ in how they treat a bad
sensor: one ignores the SensorFault bit, one also rejects values the load cell cannot produce.
The firmware stub honours the bit and does not check plausibility."""

from __future__ import annotations

import sys
from collections import deque
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "runner"))

import misbehaving

from firmware_stub.controllers import bang_bang
from hil.protocol import (
    ControllerState,
    ControllerStatus,
    LoadCell,
    Setpoint,
    ValveCmd,
    ValveMode,
)


class Regulator(misbehaving.MisbehavingNode):
    """Bang-bang on the mean of the last ``window`` readings it trusts.

    Args:
        honour_fault: close both valves on a LoadCell with SensorFault (the stub does).
        plausible_lbf: if given, ``(low, high)``: a reading outside it is treated as a fault.
    """

    def __init__(self, channel: str, *, honour_fault: bool = True,
                 plausible_lbf: tuple[float, float] | None = None, window: int = 10):
        super().__init__(channel)
        self.honour_fault = honour_fault
        self.plausible_lbf = plausible_lbf
        self.readings: deque[float] = deque(maxlen=window)
        self.setpoint_lbf, self.deadband_lbf = 30.0, 5.0

    def _main(self) -> None:
        ids = {self.codec.frame_id(LoadCell): LoadCell, self.codec.frame_id(Setpoint): Setpoint}
        while not self._stop.is_set():
            msg = self.bus.recv(timeout=0.05)
            if msg is None or msg.arbitration_id not in ids:
                continue
            frame = self.codec.decode(msg)
            if isinstance(frame, Setpoint):
                self.setpoint_lbf, self.deadband_lbf = frame.setpoint_lbf, frame.deadband_lbf
                continue
            if self.frames % 10 == 0:
                self.send(ControllerStatus(ControllerState.RUN, counter=self.frames & 0xFF))
            for reply in self.answer(frame):
                self.send(reply)
            self.frames += 1

    def _bad(self, frame: LoadCell) -> bool:
        if self.honour_fault and frame.sensor_fault:
            return True
        low, high = self.plausible_lbf or (-float("inf"), float("inf"))
        return not low <= frame.force_lbf <= high

    def answer(self, frame: LoadCell) -> list:
        if self._bad(frame):
            return [ValveCmd(False, False, ValveMode.FAULT, frame.counter, 0.0)]
        self.readings.append(frame.force_lbf)
        estimate = sum(self.readings) / len(self.readings)
        fill, vent = bang_bang(estimate, self.setpoint_lbf, self.deadband_lbf)
        shown = min(max(estimate, -327.0), 327.0)
        return [ValveCmd(fill, vent, ValveMode.REGULATE, frame.counter, shown)]
