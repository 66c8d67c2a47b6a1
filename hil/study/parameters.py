"""The parameters a study may vary, and how one run applies them.

A study samples these by name (``fill_rate_factor = 0.85``); a run receives them as
``RunOptions.overrides`` and :func:`apply_overrides` turns them into a changed plant profile and
run options. Each parameter's name carries its unit; a ``_factor`` is relative to the plant
profile's own value. The limits are those of the profile field the parameter sets, so a value
a study draws is one a profile could have said.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from hil.errors import ConfigError
from hil.plant.profile import PlantProfile

if TYPE_CHECKING:  # run.py imports this module lazily; no cycle at run time
    from hil.runner.run import RunOptions


@dataclass(frozen=True)
class Parameter:
    """One uncertain quantity: its allowed range and what it sets."""

    name: str
    low: float
    high: float
    low_open: bool
    doc: str

    def allows(self, value: float) -> bool:
        above = value > self.low if self.low_open else value >= self.low
        return math.isfinite(value) and above and value <= self.high

    def describe(self) -> str:
        return f"a number {'>' if self.low_open else '>='} {self.low:g} and <= {self.high:g}"


def _p(name: str, low: float, high: float, doc: str, *, low_open: bool = False) -> Parameter:
    return Parameter(name, low, high, low_open, doc)


#: Every parameter a study may vary, by name.
PARAMETERS: dict[str, Parameter] = {p.name: p for p in (
    _p("fill_rate_factor", 0.0, 10.0, "the fill valve's buoyancy rate relative to the "
       "profile's fill.rate_lbf_per_s (and the orifice derived from it)", low_open=True),
    _p("vent_rate_factor", 0.0, 10.0, "the vent valve's buoyancy rate relative to the "
       "profile's vent.rate_lbf_per_s", low_open=True),
    _p("noise_sigma_lbf", 0.0, 1000.0, "the load cell's noise standard deviation "
       "(loadcell.noise.sigma_lbf)"),
    _p("noise_ma_reduction", 0.0, 1.0, "the noise's correlation, as the fraction by which a "
       "ma_window-sample moving average cuts its σ (loadcell.noise.ma_reduction: 0.563 in the "
       "paper, 0.776 for white noise over 20 samples; lower is more correlated)",
       low_open=True),
    _p("depth_m", 0.0, 11_000.0, "the vehicle's depth (environment.depth_m); not with a "
       "scenario that has a depth profile"),
    _p("payload_lbf", -10_000.0, 10_000.0, "wet weight added to the vehicle from the start "
       "(vehicle.wet_weight_lbf + payload_lbf, which must stay > 0)"),
    _p("supply_pressure_bar", 0.0, 1000.0, "the cylinder's initial absolute pressure "
       "(cylinder.initial_pressure_bar; the constant-flow fill model only runs out of it)",
       low_open=True),
    _p("controller_latency_ms", 0.0, 1000.0, "when after each sample the controller's reply "
       "takes effect (fast mode; RunOptions.controller_latency_s)"),
)}


def check_name(name: str, *, source: str | None = None, field: str | None = None) -> Parameter:
    """The parameter called ``name``, or a ConfigError listing the known ones."""
    try:
        return PARAMETERS[name]
    except KeyError:
        raise ConfigError(f"unknown parameter; known: {', '.join(sorted(PARAMETERS))}",
                          source=source, field=field or name) from None


def check_value(name: str, value: Any, *, source: str | None = None,
                field: str | None = None) -> float:
    """``value`` as a float if ``name`` allows it, else a ConfigError naming the field."""
    parameter = check_name(name, source=source, field=field)
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"expected a number, got {value!r}", source=source,
                          field=field or name)
    if not parameter.allows(float(value)):
        raise ConfigError(f"got {value!r}, expected {parameter.describe()}", source=source,
                          field=field or name)
    return float(value)


def _scaled(profile_part: Any, factor: float) -> Any:
    return dataclasses.replace(profile_part, rate_lbf_per_s=profile_part.rate_lbf_per_s * factor)


_PROFILE_SETTERS: dict[str, Callable[[PlantProfile, float], PlantProfile]] = {
    "fill_rate_factor": lambda p, v: dataclasses.replace(p, fill=_scaled(p.fill, v)),
    "vent_rate_factor": lambda p, v: dataclasses.replace(p, vent=_scaled(p.vent, v)),
    "noise_sigma_lbf": lambda p, v: dataclasses.replace(p, loadcell=dataclasses.replace(
        p.loadcell, noise=dataclasses.replace(p.loadcell.noise, sigma_lbf=v))),
    "noise_ma_reduction": lambda p, v: dataclasses.replace(p, loadcell=dataclasses.replace(
        p.loadcell, noise=dataclasses.replace(p.loadcell.noise, ma_reduction=v))),
    "depth_m": lambda p, v: dataclasses.replace(p, environment=dataclasses.replace(
        p.environment, depth_m=v)),
    "payload_lbf": lambda p, v: dataclasses.replace(p, vehicle=dataclasses.replace(
        p.vehicle, wet_weight_lbf=p.vehicle.wet_weight_lbf + v)),
    "supply_pressure_bar": lambda p, v: dataclasses.replace(p, cylinder=dataclasses.replace(
        p.cylinder, initial_pressure_bar=v)),
}


def apply_overrides(
    profile: PlantProfile, options: RunOptions, *, has_depth_profile: bool = False
) -> tuple[PlantProfile, RunOptions]:
    """The plant profile and run options with ``options.overrides`` applied.

    Raises:
        ConfigError: naming the parameter, for an unknown name, a value out of its range, or a
            combination the plant cannot be (a cylinder below the ambient pressure at that
            depth, a wet weight <= 0, noise no AR(1) process has).
    """
    for name, value in sorted(options.overrides.items()):
        check_value(name, value, field=f"parameter {name}")
        if name == "controller_latency_ms":
            options = dataclasses.replace(options, controller_latency_s=float(value) / 1000.0)
            continue
        if name == "depth_m" and has_depth_profile:
            raise ConfigError("the scenario sets the depth over time (disturbances."
                              "depth_profile_m); vary it there, not with depth_m",
                              field=f"parameter {name}")
        profile = _PROFILE_SETTERS[name](profile, float(value))
    if options.overrides:
        check_profile(profile, options.overrides)
    return profile, options


def check_profile(profile: PlantProfile, overrides: Mapping[str, float]) -> None:
    """Refuse a profile the overrides made impossible (the checks a profile file gets)."""
    where = "parameters " + ", ".join(f"{k}={v:g}" for k, v in sorted(overrides.items()))
    if profile.vehicle.wet_weight_lbf <= 0:
        raise ConfigError(f"a wet weight of {profile.vehicle.wet_weight_lbf:g} lbf; expected "
                          "> 0 (payload_lbf takes more than the vehicle weighs)", field=where)
    for part in (profile.fill, profile.vent):
        if not 0 < part.rate_lbf_per_s <= 1000.0:
            raise ConfigError(f"a valve rate of {part.rate_lbf_per_s:g} lbf/s; expected > 0 "
                              "and <= 1000", field=where)
    try:
        profile.validate()
        profile.loadcell.noise.validate()
        if profile.loadcell.noise.model in ("paper", "emi"):
            from hil.sensors.noise import calibrate_ar1

            noise = profile.loadcell.noise
            calibrate_ar1(noise.sigma_lbf, noise.ma_window, noise.ma_reduction)
    except ConfigError as error:
        raise ConfigError(f"{error.field}: {error.message}" if error.field else error.message,
                          field=where) from None


def check_corners(profile: PlantProfile, supports: Mapping[str, tuple[float, float]], *,
                  has_depth_profile: bool = False, source: str | None = None) -> None:
    """Refuse a study some of whose draws could not run, before it starts: every corner of
    the parameters' ranges (``supports``: name → (low, high)) applied to ``profile``.

    Raises:
        ConfigError: naming ``source`` and the corner that cannot be, e.g. the lowest supply
            pressure at the greatest depth.
    """
    import itertools

    from hil.runner.run import RunOptions

    names = sorted(supports)
    for corner in itertools.product(*(sorted(set(supports[n])) for n in names)):
        overrides = dict(zip(names, corner, strict=True))
        try:
            apply_overrides(profile, RunOptions(overrides=overrides),
                            has_depth_profile=has_depth_profile)
        except ConfigError as error:
            raise ConfigError(f"some draws cannot run: {error}", source=source,
                              field="uncertainty") from None
