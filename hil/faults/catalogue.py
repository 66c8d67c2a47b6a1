"""The catalogue of fault kinds: what each does, its parameters with units and defaults, and the
checks that must catch it.

Each seam module declares its own kinds in a ``KINDS`` tuple next to the code that plays them
(:mod:`hil.faults.sensor`, :mod:`hil.faults.plant`, :mod:`hil.faults.bus`,
:mod:`hil.faults.controller`); this module gathers them. Adding a kind means one entry in its
seam's ``KINDS`` and its behaviour beside it; ``hil faults`` and ``docs/faults.md`` list it.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from functools import cache

#: The seam modules, in the data flow's order.
SEAM_MODULES = ("hil.faults.sensor", "hil.faults.plant", "hil.faults.bus",
                "hil.faults.controller")

#: Name endings and their units, longest first.
_UNITS = (("_lbf_per_s", "lbf/s"), ("_per_s", "1/s"), ("_lbf", "lbf"), ("_ms", "ms"),
          ("_hz", "Hz"), ("_s", "s"))


@dataclass(frozen=True)
class Param:
    """One parameter of a fault kind; its unit is in its name (``offset_lbf``, ``delay_ms``)."""

    name: str
    default: float
    doc: str
    ge: float | None = None
    le: float | None = None
    integer: bool = False

    @property
    def unit(self) -> str:
        """The unit its name ends in (``offset_lbf`` → ``lbf``); empty for a ratio, a count or
        a flag."""
        for suffix, unit in _UNITS:
            if self.name.endswith(suffix):
                return unit
        return ""

    def check(self, value: float) -> str | None:
        """Why ``value`` is not allowed, or None."""
        if self.integer and value != int(value):
            return f"expected a whole number, got {value:g}"
        if self.ge is not None and value < self.ge:
            return f"expected >= {self.ge:g}, got {value:g}"
        if self.le is not None and value > self.le:
            return f"expected <= {self.le:g}, got {value:g}"
        return None


@dataclass(frozen=True)
class FaultKind:
    """A kind of fault.

    Attributes:
        name: ``seam.what``, e.g. ``sensor.stuck``.
        doc: one line: what the fault does to the bench's world.
        params: its parameters, in the order ``hil faults`` lists them.
        exercises: the checks that must react to it.
        realtime_only: True when only a real-time run can play it.
    """

    name: str
    doc: str
    params: tuple[Param, ...] = ()
    exercises: tuple[str, ...] = ()
    realtime_only: bool = False

    def param(self, name: str) -> Param | None:
        return next((p for p in self.params if p.name == name), None)

    def defaults(self) -> dict[str, float]:
        return {p.name: p.default for p in self.params}


@cache
def catalogue() -> dict[str, FaultKind]:
    """Every fault kind by name, gathered from the seam modules."""
    kinds: dict[str, FaultKind] = {}
    for module_name in SEAM_MODULES:
        module = importlib.import_module(module_name)
        for kind in getattr(module, "KINDS", ()):
            if kind.name in kinds:
                raise RuntimeError(f"fault kind {kind.name!r} declared twice")
            kinds[kind.name] = kind
    return kinds
