"""Distributions of a study's parameters, read from the ``[uncertainty]`` table of a scenario or
study file.

Each key is a parameter of :mod:`hil.study.parameters` (unit in its name); its value is one of::

    controller_latency_ms = 20                                      # fixed
    fill_rate_factor = { uniform = [0.8, 1.2] }                     # low, high
    vent_rate_factor = { normal = [1.0, 0.1], min = 0.7, max = 1.3 }  # mean, sd; truncated
    noise_sigma_lbf  = { values = [2.19, 3.0, 4.0] }                # one of these, equally
    depth_m          = { values = [6.1, 20.0], weights = [3, 1] }   # ... or weighted

A normal is truncated to ``[min, max]`` (default: the parameter's own range) and sampled by
inverting its CDF, one uniform number per draw. Every bound, mean and listed value must lie in
the parameter's range, so no draw can be a value a profile would refuse.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from hil.errors import ConfigError
from hil.study.parameters import check_name, check_value


@dataclass(frozen=True)
class Fixed:
    value: float

    def sample(self, rng: np.random.Generator) -> float:
        return self.value

    def support(self) -> tuple[float, float]:
        return self.value, self.value

    def to_dict(self) -> dict[str, Any]:
        return {"fixed": self.value}


@dataclass(frozen=True)
class Uniform:
    low: float
    high: float

    def sample(self, rng: np.random.Generator) -> float:
        return float(self.low + (self.high - self.low) * rng.random())

    def support(self) -> tuple[float, float]:
        return self.low, self.high

    def to_dict(self) -> dict[str, Any]:
        return {"uniform": [self.low, self.high]}


@dataclass(frozen=True)
class TruncatedNormal:
    mean: float
    sd: float
    low: float
    high: float

    def sample(self, rng: np.random.Generator) -> float:
        dist = statistics.NormalDist(self.mean, self.sd)
        lo, hi = dist.cdf(self.low), dist.cdf(self.high)
        # Keep u strictly inside (0, 1): inv_cdf refuses the ends.
        u = min(max(lo + (hi - lo) * rng.random(), 1e-300), 1.0 - 1e-16)
        return float(min(max(dist.inv_cdf(u), self.low), self.high))

    def support(self) -> tuple[float, float]:
        return self.low, self.high

    def to_dict(self) -> dict[str, Any]:
        return {"normal": [self.mean, self.sd], "min": self.low, "max": self.high}


@dataclass(frozen=True)
class Choice:
    values: tuple[float, ...]
    weights: tuple[float, ...] | None = None

    def sample(self, rng: np.random.Generator) -> float:
        if self.weights is None:
            return self.values[int(rng.integers(len(self.values)))]
        total = sum(self.weights)
        return self.values[int(rng.choice(len(self.values), p=[w / total for w in self.weights]))]

    def support(self) -> tuple[float, float]:
        return min(self.values), max(self.values)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"values": list(self.values)}
        if self.weights is not None:
            out["weights"] = list(self.weights)
        return out


Distribution = Fixed | Uniform | TruncatedNormal | Choice

#: The keys a distribution table may hold, by kind.
_KINDS = {"uniform": set(), "normal": {"min", "max"}, "values": {"weights"}}


def _numbers(value: Any, n: int | None, where: str, source: str | None) -> list[float]:
    if not isinstance(value, list) or (n is not None and len(value) != n) or not value:
        want = f"a list of {n} numbers" if n else "a non-empty list of numbers"
        raise ConfigError(f"expected {want}, got {value!r}", source=source, field=where)
    out = []
    for i, v in enumerate(value):
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise ConfigError(f"expected a finite number, got {v!r}", source=source,
                              field=f"{where}[{i}]")
        out.append(float(v))
    return out


def parse_distribution(name: str, value: Any, *, source: str | None = None,
                       prefix: str = "uncertainty") -> Distribution:
    """One distribution from its TOML value (see the module docstring).

    Raises:
        ConfigError: naming ``source`` and ``prefix.name`` (and the key inside), for an unknown
            parameter or kind, a wrong type, or a value outside the parameter's range.
    """
    where = f"{prefix}.{name}"
    parameter = check_name(name, source=source, field=where)
    if not isinstance(value, Mapping):
        return Fixed(check_value(name, value, source=source, field=where))
    kinds = [k for k in _KINDS if k in value]
    if len(kinds) != 1:
        raise ConfigError(f"expected exactly one of uniform = [low, high], normal = [mean, sd] "
                          f"or values = [...], got {dict(value)!r}", source=source, field=where)
    kind = kinds[0]
    unknown = sorted(set(value) - {kind} - _KINDS[kind])
    if unknown:
        raise ConfigError(f"unknown key; allowed with {kind}: "
                          f"{', '.join(sorted({kind} | _KINDS[kind]))}", source=source,
                          field=f"{where}.{unknown[0]}")
    sub = f"{where}.{kind}"
    if kind == "uniform":
        low, high = _numbers(value[kind], 2, sub, source)
        for v in (low, high):
            check_value(name, v, source=source, field=sub)
        if not low < high:
            raise ConfigError(f"got [{low:g}, {high:g}]; expected low < high (a fixed value is "
                              "written as a plain number)", source=source, field=sub)
        return Uniform(low, high)
    if kind == "normal":
        mean, sd = _numbers(value[kind], 2, sub, source)
        check_value(name, mean, source=source, field=f"{sub}[0]")
        if not sd > 0:
            raise ConfigError(f"got sd = {sd:g}; expected sd > 0", source=source,
                              field=f"{sub}[1]")
        bounds = []
        for key, default in (("min", parameter.low), ("max", parameter.high)):
            if key in value:
                bound = _numbers([value[key]], 1, f"{where}.{key}", source)[0]
                check_value(name, bound, source=source, field=f"{where}.{key}")
            else:
                bound = default
            bounds.append(bound)
        low, high = bounds
        if not low <= mean <= high or not low < high:
            raise ConfigError(f"got min {low:g}, mean {mean:g}, max {high:g}; expected "
                              "min <= mean <= max and min < max", source=source, field=where)
        if parameter.low_open and low == parameter.low:
            # The parameter's own open end is not a value it may take: stop just inside.
            low = math.nextafter(low, math.inf)
        return TruncatedNormal(mean, sd, low, high)
    values = _numbers(value[kind], None, sub, source)
    for i, v in enumerate(values):
        check_value(name, v, source=source, field=f"{sub}[{i}]")
    weights = None
    if "weights" in value:
        weights = _numbers(value["weights"], len(values), f"{where}.weights", source)
        if any(w < 0 for w in weights) or not sum(weights) > 0:
            raise ConfigError(f"got {weights}; expected weights >= 0, not all 0",
                              source=source, field=f"{where}.weights")
        weights = tuple(weights)
    return Choice(tuple(values), weights)


@dataclass(frozen=True)
class Uncertainty:
    """A study's distributions, by parameter name (sorted; empty: every case nominal)."""

    distributions: tuple[tuple[str, Distribution], ...] = ()

    def __bool__(self) -> bool:
        return bool(self.distributions)

    @property
    def names(self) -> list[str]:
        return [name for name, _ in self.distributions]

    def to_dict(self) -> dict[str, Any]:
        """The TOML-shaped description (and the study's fingerprint in a results table)."""
        return {name: dist.to_dict() for name, dist in self.distributions}

    def merged(self, over: Uncertainty) -> Uncertainty:
        """These distributions with ``over``'s replacing those of the same name."""
        table = dict(self.distributions)
        table.update(over.distributions)
        return Uncertainty(tuple(sorted(table.items())))


def parse_uncertainty(table: Any, *, source: str | None = None,
                      prefix: str = "uncertainty") -> Uncertainty:
    """An :class:`Uncertainty` from a TOML ``[uncertainty]`` table."""
    if not isinstance(table, Mapping):
        raise ConfigError(f"expected a table of parameter = distribution, got {table!r}",
                          source=source, field=prefix)
    return Uncertainty(tuple(sorted(
        (name, parse_distribution(name, value, source=source, prefix=prefix))
        for name, value in table.items())))
