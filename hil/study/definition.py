"""A study file: which scenario, controllers, deadbands and how many draws, under what
uncertainty, from which root seed (``hil sweep --study FILE``)::

    scenario = "paper-step"
    controllers = ["ma", "kf"]
    deadbands_lbf = [7, 5, 2.5, 1.25]
    cases = 50                  # draws per controller and deadband
    root_seed = 2026
    # duration_s = 120          # cut the scenario short

    [uncertainty]               # over the scenario's own [uncertainty], key by key
    fill_rate_factor = { uniform = [0.8, 1.2] }

Every key is optional; the command line's options win over the file's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hil.config import load_toml
from hil.errors import ConfigError
from hil.runner.controller import STUB_CONTROLLERS as CONTROLLERS
from hil.study.seeds import MAX_ROOT_SEED
from hil.study.uncertainty import Uncertainty, parse_uncertainty

#: The most draws per (controller, deadband) a study may ask for.
MAX_CASES = 100_000


@dataclass(frozen=True)
class StudyFile:
    """What a study file said (None: not said, the command line or the default decides)."""

    scenario: str | None = None
    controllers: list[str] | None = None
    deadbands_lbf: list[float] | None = None
    cases: int | None = None
    root_seed: int | None = None
    duration_s: float | None = None
    uncertainty: Uncertainty = field(default_factory=Uncertainty)


def _number(value: Any, where: str, source: str, *, integer: bool = False) -> Any:
    ok = not isinstance(value, bool) and isinstance(value, int if integer else int | float)
    if not ok or (not integer and not math.isfinite(value)):
        raise ConfigError(f"expected {'an integer' if integer else 'a number'}, got {value!r}",
                          source=source, field=where)
    return value


def load_study(path: str | Path) -> StudyFile:
    """Read and validate a study file.

    Raises:
        ConfigError: naming the file and the key, for an unknown key, a wrong type or a value
            out of range.
    """
    source = str(path)
    table = load_toml(path, "a study file (.toml)")
    allowed = {"scenario", "controllers", "deadbands_lbf", "cases", "root_seed", "duration_s",
               "uncertainty"}
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise ConfigError(f"unknown key; allowed here: {', '.join(sorted(allowed))}",
                          source=source, field=unknown[0])
    out: dict[str, Any] = {}
    if "scenario" in table:
        if not isinstance(table["scenario"], str) or not table["scenario"]:
            raise ConfigError(f"expected a scenario name or path, got {table['scenario']!r}",
                              source=source, field="scenario")
        scenario = table["scenario"]
        relative = Path(path).parent / scenario
        # A path in the file is relative to the file, as a reader would expect.
        out["scenario"] = str(relative) if scenario.endswith(".toml") and relative.exists() \
            else scenario
    if "controllers" in table:
        value = table["controllers"]
        if not isinstance(value, list) or not value or any(c not in CONTROLLERS for c in value):
            raise ConfigError(f"got {value!r}; expected a non-empty list of "
                              f"{', '.join(CONTROLLERS)}", source=source, field="controllers")
        out["controllers"] = list(value)
    if "deadbands_lbf" in table:
        value = table["deadbands_lbf"]
        if not isinstance(value, list) or not value:
            raise ConfigError(f"expected a non-empty list of deadbands, got {value!r}",
                              source=source, field="deadbands_lbf")
        bands = [_number(v, f"deadbands_lbf[{i}]", source) for i, v in enumerate(value)]
        for i, band in enumerate(bands):
            if not 0 < band <= 100:
                raise ConfigError(f"got {band!r}; expected > 0 and <= 100 lbf", source=source,
                                  field=f"deadbands_lbf[{i}]")
        out["deadbands_lbf"] = [float(b) for b in bands]
    if "cases" in table:
        cases = _number(table["cases"], "cases", source, integer=True)
        if not 1 <= cases <= MAX_CASES:
            raise ConfigError(f"got {cases}; expected 1 to {MAX_CASES}", source=source,
                              field="cases")
        out["cases"] = cases
    if "root_seed" in table:
        seed = _number(table["root_seed"], "root_seed", source, integer=True)
        if not 0 <= seed <= MAX_ROOT_SEED:
            raise ConfigError(f"got {seed}; expected 0 to {MAX_ROOT_SEED}", source=source,
                              field="root_seed")
        out["root_seed"] = seed
    if "duration_s" in table:
        duration = _number(table["duration_s"], "duration_s", source)
        if not 0 < duration <= 7 * 24 * 3600:
            raise ConfigError(f"got {duration!r}; expected > 0 and <= 604800 s",
                              source=source, field="duration_s")
        out["duration_s"] = float(duration)
    if "uncertainty" in table:
        out["uncertainty"] = parse_uncertainty(table["uncertainty"], source=source)
    return StudyFile(**out)
