"""Faults of the sensor seam: the load cell the bench plays lies, sticks or gives up.

:class:`FaultySensor` wraps the :class:`~hil.sensors.loadcell.LoadCell` the loop samples and
transforms each reading while a ``sensor.*`` window is active; outside every window it returns
the load cell's own reading untouched (the load cell is sampled every time, so its noise
sequence, and a run's healthy stretches, are the same as without faults). Each kind is one
entry in :data:`KINDS` and one function in :data:`_EFFECTS`.

A value the DBC cannot carry (``sensor.out_of_range`` beyond the signal's range) is packed by
:func:`encode_loadcell` into raw bytes, as a broken sensor front end would send it.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import can
import numpy as np

from hil.faults.catalogue import FaultKind, Param
from hil.faults.schedule import FaultSchedule, FaultWindow
from hil.protocol import Codec, FrameError, LoadCell
from hil.sensors.loadcell import LoadCell as LoadCellSensor
from hil.sensors.loadcell import LoadCellReading

_SAFETY = "safety.valve_open_during_sensor_fault_s"
_RECOVERY = "faults.recovery_s"
_ERROR = "faults.max_error_during_fault_lbf"

KINDS: tuple[FaultKind, ...] = (
    FaultKind("sensor.stuck", "the reading holds the last value before the window, whatever "
              "the force does", (), (_ERROR, _RECOVERY)),
    FaultKind("sensor.offset", "the reading is off by a constant offset_lbf",
              (Param("offset_lbf", 8.0, "added to every reading", ge=-1000.0, le=1000.0),),
              (_ERROR, _RECOVERY)),
    FaultKind("sensor.drift", "the reading drifts away at rate_lbf_per_s from the window's start",
              (Param("rate_lbf_per_s", 0.2, "drift rate", ge=-100.0, le=100.0),),
              (_ERROR, _RECOVERY)),
    FaultKind("sensor.gain", "the reading is the load cell's times gain (a bad calibration)",
              (Param("gain", 1.3, "scale factor", ge=0.0, le=100.0),), (_ERROR, _RECOVERY)),
    FaultKind("sensor.noise", "the noise is k times the load cell's own (the same colour)",
              (Param("k", 5.0, "noise amplification", ge=0.0, le=1000.0),),
              (_ERROR, "stability.rms_error_lbf", "valves.max_opens_per_min")),
    FaultKind("sensor.spikes", "a burst of outliers: each sample, with probability "
              "probability, is off by ±amplitude_lbf",
              (Param("amplitude_lbf", 40.0, "size of an outlier", ge=0.0, le=10000.0),
               Param("probability", 0.3, "chance that a sample is an outlier", ge=0.0, le=1.0)),
              (_ERROR, "valves.min_on_time_s", "valves.max_opens_per_min")),
    FaultKind("sensor.saturate", "the reading sticks at the end of the measuring range, "
              "Saturated set (high=1: the top, high=0: the bottom)",
              (Param("high", 1.0, "1: range maximum, 0: range minimum", ge=0.0, le=1.0,
                     integer=True),), (_ERROR, _RECOVERY)),
    FaultKind("sensor.fault_flag", "the LoadCell frame's SensorFault bit is set and its value is "
              "garbage (uniform over the measuring range)", (),
              (_SAFETY, _ERROR, _RECOVERY)),
    FaultKind("sensor.out_of_range", "the value is beyond the DBC's maximum of Force_lbf by "
              "beyond_lbf, SensorFault clear; the codec refuses it, so the bench packs the raw "
              "bits (saturated at the signal's width) and counts the frames",
              (Param("beyond_lbf", 100.0, "how far beyond the DBC's maximum", ge=0.0),),
              (_SAFETY, _ERROR, _RECOVERY)),
)

Effect = Callable[["FaultySensor", FaultWindow, LoadCellReading], LoadCellReading]


def _stuck(sensor: FaultySensor, window: FaultWindow, r: LoadCellReading) -> LoadCellReading:
    held = sensor.held.setdefault(id(window), sensor.previous or r)
    return r._replace(force_lbf=held.force_lbf, saturated=held.saturated)


def _adc(sensor: FaultySensor, r: LoadCellReading, value_lbf: float) -> LoadCellReading:
    value, saturated = sensor.sensor.adc(value_lbf)
    return r._replace(force_lbf=value, saturated=saturated)


def _offset(sensor, window, r):
    return _adc(sensor, r, r.force_lbf + window.params["offset_lbf"])


def _drift(sensor, window, r):
    return _adc(sensor, r, r.force_lbf + window.params["rate_lbf_per_s"]
                * (r.t_s - window.start_s))


def _gain(sensor, window, r):
    return _adc(sensor, r, r.force_lbf * window.params["gain"])


def _noise(sensor, window, r):
    # (k - 1) more of the sample's own noise on the reading as it stands: the faults applied
    # before this one (an offset, a gain) stay.
    return _adc(sensor, r, r.force_lbf + (window.params["k"] - 1.0) * sensor.sensor.last_noise_lbf)


def _spikes(sensor, window, r):
    # Both draws every sample, so the pattern does not depend on which samples were spikes.
    hit, sign = sensor.rng.random(2)
    if hit >= window.params["probability"]:
        return r
    amplitude = window.params["amplitude_lbf"]
    return _adc(sensor, r, r.force_lbf + (amplitude if sign < 0.5 else -amplitude))


def _saturate(sensor, window, r):
    p = sensor.sensor.profile
    return r._replace(force_lbf=p.range_max_lbf if window.params["high"] else p.range_min_lbf,
                      saturated=True)


def _fault_flag(sensor, window, r):
    p = sensor.sensor.profile
    garbage = p.range_min_lbf + sensor.rng.random() * (p.range_max_lbf - p.range_min_lbf)
    return _adc(sensor, r, garbage)._replace(fault=True)


def _out_of_range(sensor, window, r):
    return r._replace(force_lbf=sensor.force_range_lbf[1] + window.params["beyond_lbf"],
                      saturated=False, invalid=True)


_EFFECTS: dict[str, Effect] = {
    "sensor.stuck": _stuck, "sensor.offset": _offset, "sensor.drift": _drift,
    "sensor.gain": _gain, "sensor.noise": _noise, "sensor.spikes": _spikes,
    "sensor.saturate": _saturate, "sensor.fault_flag": _fault_flag,
    "sensor.out_of_range": _out_of_range,
}
if set(_EFFECTS) != {k.name for k in KINDS}:  # pragma: no cover - a declaration mistake
    raise RuntimeError("every sensor fault kind needs its effect, and only those")


class FaultySensor:
    """The load cell with the ``sensor.*`` windows of ``schedule`` applied to its readings.

    It has what the loop reads of a :class:`~hil.sensors.loadcell.LoadCell` (``sample``,
    ``period_s``, ``profile``, ``adc``).

    Args:
        sensor: the healthy load cell.
        schedule: the run's faults; only the ``sensor.*`` ones act here.
        rng: a seeded generator for the faults that draw (spikes, garbage); separate from the
            load cell's, so that its noise stays the same.
        force_range_lbf: the DBC's range of the LoadCell force (``sensor.out_of_range``).
    """

    def __init__(self, sensor: LoadCellSensor, schedule: FaultSchedule,
                 rng: np.random.Generator, force_range_lbf: tuple[float, float]):
        self.sensor = sensor
        self.windows = schedule.of("sensor.").windows
        self.rng = rng
        self.force_range_lbf = force_range_lbf
        self.period_s = sensor.period_s
        self.profile = sensor.profile
        self.held: dict[int, LoadCellReading] = {}  # by id(window): the reading it holds
        self.previous: LoadCellReading | None = None

    def adc(self, value_lbf: float) -> tuple[float, bool]:
        return self.sensor.adc(value_lbf)

    def sample(self, t_s: float, true_force_n: float) -> LoadCellReading:
        """The load cell's reading at ``t_s``, transformed by every window active then, in the
        schedule's order."""
        reading = self.sensor.sample(t_s, true_force_n)
        for window in self.windows:
            if window.active(t_s):
                reading = _EFFECTS[window.kind](self, window, reading)
        self.previous = reading
        return reading


def wrap_sensor(sensor: LoadCellSensor, schedule: FaultSchedule, seed: int,
                codec: Codec) -> LoadCellSensor | FaultySensor:
    """``sensor`` itself when no ``sensor.*`` fault is scheduled, else a :class:`FaultySensor`
    drawing from its own stream of ``seed``."""
    if not schedule.of("sensor."):
        return sensor
    return FaultySensor(sensor, schedule, np.random.default_rng([seed, 0x5E45]),
                        codec.field_range(LoadCell, "force_lbf"))


def encode_loadcell(codec: Codec, frame: LoadCell) -> tuple[can.Message, bool]:
    """The frame's message, and whether its force had to be packed raw: a force beyond the
    DBC's range (which the codec refuses) goes out as the raw integer its scale gives, clipped
    to the signal's width (a sensor front end cannot send more bits than it has), with good
    integrity bytes. With ``fixtures/vbs.dbc``, whose range spans the whole 24-bit signal, such
    a frame carries the signal's largest value."""
    try:
        return codec.encode(frame), False
    except FrameError:
        low, high = codec.field_range(LoadCell, "force_lbf")
        if low <= frame.force_lbf <= high or math.isnan(frame.force_lbf):
            raise
    return codec.encode(frame, beyond_range=True), True
