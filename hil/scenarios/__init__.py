"""Scenarios: the mission the bench plays (setpoints, disturbances, duration, limits).

A scenario is a TOML file in ``fixtures/scenarios/``, loaded into a validated :class:`Scenario`.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hil.checks import resolve_limits
from hil.config import from_table, load_toml, spec
from hil.errors import ConfigError
from hil.faults.parse import faults_from_tables
from hil.paths import fixtures_dir
from hil.plant.disturbances import Disturbances

#: A setpoint beyond this is no reaction force a load cell of the bench measures; the DBC's
#: range (checked before a run) is narrower.
MAX_FORCE_LBF = 100_000.0


@dataclass(frozen=True)
class SetpointProgram:
    """The reaction-force setpoint over time.

    ``square``: between ``low_lbf`` and ``high_lbf`` with ``period_s``, beginning at ``start``
    (the paper: 30 lbf amplitude, 105 s period). ``steps``: ``(t_s, setpoint_lbf)`` pairs, each
    held until the next.
    """

    kind: str = spec("square", choices=("square", "steps"))
    low_lbf: float = spec(15.0, ge=-MAX_FORCE_LBF, le=MAX_FORCE_LBF)
    high_lbf: float = spec(45.0, ge=-MAX_FORCE_LBF, le=MAX_FORCE_LBF)
    period_s: float = spec(105.0, ge=0.01, le=7 * 24 * 3600.0)
    start: str = spec("high", choices=("high", "low"))
    steps: tuple[tuple[float, float], ...] = spec(())

    def validate(self) -> None:
        if self.kind == "square" and self.low_lbf >= self.high_lbf:
            raise ConfigError(
                f"low_lbf = {self.low_lbf:g} must be below high_lbf = {self.high_lbf:g}",
                field="low_lbf",
            )
        if self.kind == "steps":
            if not self.steps:
                raise ConfigError("a 'steps' program needs at least one [t_s, setpoint_lbf]",
                                  field="steps")
            for i, (t_s, sp_lbf) in enumerate(self.steps):
                if not (0.0 <= t_s <= 7 * 24 * 3600.0 and abs(sp_lbf) <= MAX_FORCE_LBF):
                    raise ConfigError(
                        f"got ({t_s:g}, {sp_lbf:g}); expected 0 <= t_s <= 604800 and "
                        f"-{MAX_FORCE_LBF:g} <= setpoint_lbf <= {MAX_FORCE_LBF:g}",
                        field=f"steps[{i}]")
            times = [t for t, _ in self.steps]
            if times[0] != 0.0 or any(b <= a for a, b in itertools.pairwise(times)):
                raise ConfigError(
                    f"got times {times}; expected increasing times starting at 0",
                    field="steps",
                )

    def setpoint_lbf(self, t_s: float) -> float:
        """The setpoint at ``t_s``."""
        if self.kind == "steps":
            value = self.steps[0][1]
            for t, sp in self.steps:
                if t <= t_s:
                    value = sp
            return value
        first_high = self.start == "high"
        half = int(t_s // (self.period_s / 2.0))
        return self.high_lbf if (half % 2 == 0) == first_high else self.low_lbf


@dataclass(frozen=True)
class Scenario:
    """A mission for the bench: which plant, which setpoints, which disturbances, how long."""

    name: str = spec("unnamed")
    description: str = spec("")
    plant: str = spec("paper", doc="plant profile name or path")
    duration_s: float = spec(315.0, gt=0.0, le=7 * 24 * 3600.0)
    deadband_lbf: float = spec(5.0, gt=0.0, le=100.0)
    setpoint: SetpointProgram = field(default_factory=SetpointProgram)
    disturbances: Disturbances = field(default_factory=Disturbances)
    limits: tuple[tuple[str, float], ...] = ()
    #: Timed faults (``[[faults]]``, :mod:`hil.faults`): :class:`hil.faults.FaultWindow` s.
    faults: tuple = ()
    #: The ``[uncertainty]`` table: a study's distributions (:mod:`hil.study.uncertainty`); a
    #: single run uses the profile's values.
    uncertainty: Any = None

    def limit_overrides(self) -> dict[str, float]:
        return dict(self.limits)


def scenarios_dir() -> Path:
    return fixtures_dir() / "scenarios"


def known_scenarios() -> list[str]:
    """Names of the shipped scenarios."""
    return sorted(p.stem for p in scenarios_dir().glob("*.toml"))


def scenario_path(name_or_path: str | Path) -> Path:
    """The file a scenario name (``fixtures/scenarios/NAME.toml``) or path stands for.

    Raises:
        ConfigError: for a name that is no shipped scenario.
    """
    path = Path(name_or_path)
    if path.suffix != ".toml" and not path.exists():
        candidate = scenarios_dir() / f"{name_or_path}.toml"
        if not candidate.exists():
            raise ConfigError(
                f"no scenario named {str(name_or_path)!r}; known: "
                f"{', '.join(known_scenarios())}, or a path to a .toml file"
            )
        path = candidate
    return path


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a scenario by name (``fixtures/scenarios/NAME.toml``) or by path.

    Raises:
        ConfigError: naming the file and field for anything that is not a valid scenario.
    """
    path = scenario_path(name_or_path)
    table = load_toml(path, "a scenario (.toml)")
    table.setdefault("name", path.stem)
    limits = table.pop("limits", {})
    if not isinstance(limits, dict):
        raise ConfigError(f"expected a table of check = bound, got {limits!r}",
                          source=str(path), field="limits")
    try:
        resolve_limits(limits)
    except ConfigError as error:
        raise ConfigError(error.message, source=str(path), field=error.field) from None
    faults = faults_from_tables(table.pop("faults", []), str(path))
    uncertainty = None
    if "uncertainty" in table:
        from hil.study.uncertainty import parse_uncertainty

        uncertainty = parse_uncertainty(table.pop("uncertainty"), source=str(path))
    scenario = from_table(Scenario, table, source=str(path))
    return Scenario(**{**scenario.__dict__, "limits": tuple(limits.items()), "faults": faults,
                       "uncertainty": uncertainty})


#: The most samples one run may record: about 0.5 kB of memory each while it runs (trace row,
#: record arrays), so 10 million is some 5 GB; a week at 10 Hz is 6 million.
MAX_SAMPLES = 10_000_000


def check_run_fits(scenario: Scenario, sample_rate_hz: float, deadband_lbf: float,
                   codec=None) -> int:
    """The number of samples the run will take, after refusing a run that cannot be done.

    Checked before a bus opens or a file is written: at least one load-cell sample, at most
    :data:`MAX_SAMPLES`, and every setpoint and the deadband inside the DBC's signal ranges
    (a frame the codec cannot encode would otherwise stop the run halfway).

    Raises:
        ConfigError: naming the scenario and the field, and what is allowed.
    """
    samples = round(scenario.duration_s * sample_rate_hz)
    source = scenario.name
    if samples < 1:
        raise ConfigError(
            f"{scenario.duration_s:g} s at {sample_rate_hz:g} Hz is not one load-cell sample; "
            f"expected a duration of at least {1.0 / sample_rate_hz:g} s", field="duration_s",
            source=source)
    if samples > MAX_SAMPLES:
        raise ConfigError(
            f"{scenario.duration_s:g} s at {sample_rate_hz:g} Hz is {samples:,} samples; a run "
            f"records at most {MAX_SAMPLES:,} (about 0.5 kB of memory each): shorten it",
            field="duration_s", source=source)
    from hil.protocol import Setpoint

    if codec is not None and codec.has(Setpoint):
        sp_min, sp_max = codec.field_range(Setpoint, "setpoint_lbf")
        program = scenario.setpoint
        values = ([v for _, v in program.steps] if program.kind == "steps"
                  else [program.low_lbf, program.high_lbf])
        for value in values:
            if not sp_min <= value <= sp_max:
                raise ConfigError(
                    f"setpoint {value:g} lbf is outside the DBC's "
                    f"{codec.signal_of(Setpoint, 'setpoint_lbf')} range "
                    f"[{sp_min:g}, {sp_max:g}] lbf", field="setpoint", source=source)
    if codec is not None and codec.has(Setpoint, "deadband_lbf"):
        db_min, db_max = codec.field_range(Setpoint, "deadband_lbf")
        resolution = codec.field_resolution(Setpoint, "deadband_lbf")
        if not max(db_min, resolution) <= deadband_lbf <= db_max:
            raise ConfigError(
                f"deadband {deadband_lbf:g} lbf is outside the DBC's "
                f"{codec.signal_of(Setpoint, 'deadband_lbf')} range "
                f"[{max(db_min, resolution):g}, {db_max:g}] lbf (its resolution is "
                f"{resolution:g} lbf)", field="deadband_lbf", source=source)
    return samples
