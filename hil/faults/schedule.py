"""Faults as plain data: which disturbance acts, from when, until when, with which parameters.

A :class:`FaultWindow` is what a user asks for (in a scenario's ``[[faults]]``, on the command
line as ``KIND@START[+DURATION][:key=value,...]``, or in a pytest ``hil_run(faults=[...])``); a
:class:`FaultSchedule` is a run's windows, validated against the catalogue
(:mod:`hil.faults.catalogue`). Each seam (sensor, plant, bus, controller) takes the windows of its
own kinds and acts on them; nothing here does I/O.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType


@dataclass(frozen=True)
class FaultWindow:
    """One fault: ``kind`` acts on ``[start_s, end_s)`` of simulated (or mission) time.

    Attributes:
        kind: a catalogue name, e.g. ``"valve.fill_stuck_open"``.
        start_s: when it begins, seconds from the start of the run.
        end_s: when it ends; None means to the end of the run.
        params: the kind's parameters by name (units in the names), defaults filled in.
    """

    kind: str
    start_s: float
    end_s: float | None = None
    params: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "params", MappingProxyType(dict(self.params)))

    @property
    def seam(self) -> str:
        """The part of the bench the fault acts on: ``sensor``, ``valve``, ``bus``, ..."""
        return self.kind.split(".", 1)[0]

    @property
    def duration_s(self) -> float | None:
        return None if self.end_s is None else self.end_s - self.start_s

    def active(self, t_s: float) -> bool:
        """Whether the fault acts at ``t_s`` (start inclusive, end exclusive)."""
        return self.start_s <= t_s and (self.end_s is None or t_s < self.end_s)

    def spec(self) -> str:
        """The command-line form, ``KIND@START[+DURATION][:k=v,...]``, that parses back to it."""
        text = f"{self.kind}@{self.start_s:g}"
        if self.end_s is not None:
            text += f"+{self.end_s - self.start_s:g}"
        if self.params:
            text += ":" + ",".join(f"{k}={v:g}" for k, v in self.params.items())
        return text

    def as_dict(self) -> dict:
        """The report.json form."""
        return {"kind": self.kind, "start_s": self.start_s, "end_s": self.end_s,
                "params": dict(self.params), "spec": self.spec()}


@dataclass(frozen=True)
class FaultSchedule:
    """A run's faults, in the order given."""

    windows: tuple[FaultWindow, ...] = ()

    def __bool__(self) -> bool:
        return bool(self.windows)

    def __iter__(self):
        return iter(self.windows)

    def __len__(self) -> int:
        return len(self.windows)

    def of(self, *prefixes: str) -> FaultSchedule:
        """The windows whose kind starts with one of ``prefixes`` (e.g. ``"sensor."``)."""
        return FaultSchedule(tuple(w for w in self.windows if w.kind.startswith(prefixes)))

    def active_at(self, t_s: float) -> tuple[FaultWindow, ...]:
        return tuple(w for w in self.windows if w.active(t_s))

    def names_at(self, t_s: float) -> str:
        """The kinds active at ``t_s``, joined by ``+`` (the trace's ``faults`` column)."""
        return "+".join(w.kind for w in self.windows if w.active(t_s))

    @classmethod
    def of_windows(cls, windows: Iterable[FaultWindow]) -> FaultSchedule:
        return cls(tuple(windows))
