"""Faults of the plant seam: valves that jam, leak or lag, a supply that fails, a leaking chamber.

Each fault turns the *commanded* valve state (what the controller's last ValveCmd said) into the
*effective* one (what the hardware does), as a flow fraction of a healthy open valve per valve:
:func:`effective_valves` is that pure function, and :class:`FaultyPlant` wraps the
:class:`~hil.plant.model.PlantModel` so that its ``step`` integrates the effective flows, split
at every moment one of them changes (a window's start or end, a slow valve catching up). The
loop never branches on a fault: it asks the plant for ``effective_valves`` for the trace.
Each kind is one entry in :data:`KINDS` and one function in :data:`_EFFECTS`.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable

from hil.faults.catalogue import FaultKind, Param
from hil.faults.schedule import FaultSchedule, FaultWindow
from hil.plant.model import PlantModel, PlantState

_STAB = ("stability.max_settling_time_s", "stability.min_time_in_band")
_FAULTS = ("faults.max_error_during_fault_lbf", "faults.recovery_s")
_FRACTION = Param("fraction", 0.05, "flow while commanded closed, as a fraction of open flow",
                  ge=0.0, le=1.0)

KINDS: tuple[FaultKind, ...] = (
    FaultKind("valve.fill_stuck_open", "the fill valve passes full flow whatever it is told",
              (), (*_FAULTS, *_STAB, "plant.off_bottom_s")),
    FaultKind("valve.fill_stuck_closed", "the fill valve passes nothing whatever it is told",
              (), (*_FAULTS, *_STAB)),
    FaultKind("valve.vent_stuck_open", "the vent valve passes full flow whatever it is told",
              (), (*_FAULTS, *_STAB, "gas.waste_ratio")),
    FaultKind("valve.vent_stuck_closed", "the vent valve passes nothing whatever it is told",
              (), (*_FAULTS, *_STAB)),
    FaultKind("valve.fill_leak", "the fill valve passes fraction of its flow while closed",
              (_FRACTION,), (*_FAULTS, "gas.waste_ratio", "valves.max_opens_per_min")),
    FaultKind("valve.vent_leak", "the vent valve passes fraction of its flow while closed",
              (_FRACTION,), (*_FAULTS, "gas.waste_ratio", "valves.max_opens_per_min")),
    FaultKind("valve.slow", "both valves follow each command late: open_delay_s to open, "
              "close_delay_s to close (a sticky solenoid)",
              (Param("open_delay_s", 0.5, "command open → flow starts", ge=0.0, le=60.0),
               Param("close_delay_s", 0.5, "command closed → flow stops", ge=0.0, le=60.0)),
              ("stability.max_overshoot_lbf", "stability.limit_cycle_segments", *_FAULTS)),
    FaultKind("supply.empty", "the supply gives no air: an open fill valve passes nothing",
              (), (*_FAULTS, *_STAB)),
    FaultKind("supply.regulator_fail", "the regulator fails open: an open fill valve passes "
              "flow_factor times its regulated flow",
              (Param("flow_factor", 3.0, "fill flow over the healthy one", ge=0.0, le=100.0),),
              ("stability.max_overshoot_lbf", *_FAULTS, "valves.min_on_time_s")),
    FaultKind("chamber.leak", "air escapes the chamber all the time, as fraction of the vent's "
              "open flow, on top of the vent",
              (Param("fraction", 0.02, "leak as a fraction of the vent's open flow", ge=0.0,
                     le=10.0),),
              (*_FAULTS, "gas.waste_ratio", "valves.max_opens_per_min")),
)

#: (fill, vent) flow fractions → the same with one window's fault applied.
Effect = Callable[[FaultWindow, float, float], tuple[float, float]]

_EFFECTS: dict[str, Effect] = {
    "valve.fill_stuck_open": lambda w, f, v: (1.0, v),
    "valve.fill_stuck_closed": lambda w, f, v: (0.0, v),
    "valve.vent_stuck_open": lambda w, f, v: (f, 1.0),
    "valve.vent_stuck_closed": lambda w, f, v: (f, 0.0),
    "valve.fill_leak": lambda w, f, v: (max(f, w.params["fraction"]), v),
    "valve.vent_leak": lambda w, f, v: (f, max(v, w.params["fraction"])),
    "supply.empty": lambda w, f, v: (0.0, v),
    "supply.regulator_fail": lambda w, f, v: (f * w.params["flow_factor"], v),
    "chamber.leak": lambda w, f, v: (f, v + w.params["fraction"]),
}
#: The order the effects apply in, whatever the schedule's: the valve's mechanics first (jammed,
#: then leaking past its seat), then what feeds it, then the chamber.
_ORDER = ("valve.fill_stuck_open", "valve.fill_stuck_closed", "valve.vent_stuck_open",
          "valve.vent_stuck_closed", "valve.fill_leak", "valve.vent_leak", "supply.empty",
          "supply.regulator_fail", "chamber.leak")
if set(_EFFECTS) | {"valve.slow"} != {k.name for k in KINDS}:  # pragma: no cover
    raise RuntimeError("every plant fault kind needs its effect, and only those")


def _lagged(command: bool, since_s: float, t_s: float, window: FaultWindow) -> bool:
    """A slow valve: the command it was given at ``since_s`` shows only after its delay."""
    delay = window.params["open_delay_s" if command else "close_delay_s"]
    return command if t_s - since_s >= delay else not command


def effective_valves(
    windows: tuple[FaultWindow, ...],
    t_s: float,
    fill: bool,
    vent: bool,
    fill_since_s: float = -math.inf,
    vent_since_s: float = -math.inf,
) -> tuple[float, float]:
    """The effective (fill, vent) flow fractions at ``t_s`` of the commanded ``fill`` and
    ``vent``, given since ``fill_since_s`` and ``vent_since_s``, under the windows active then.

    1.0 is a healthy open valve, 0.0 a closed one; a leak or a failed regulator gives other
    fractions (above 1 for a regulator that fails open)."""
    active = [w for w in windows if w.active(t_s)]
    for w in active:
        if w.kind == "valve.slow":
            fill = _lagged(fill, fill_since_s, t_s, w)
            vent = _lagged(vent, vent_since_s, t_s, w)
    f, v = (1.0 if fill else 0.0), (1.0 if vent else 0.0)
    for kind in _ORDER:
        for w in active:
            if w.kind == kind:
                f, v = _EFFECTS[kind](w, f, v)
    return f, v


class FaultyPlant:
    """A :class:`~hil.plant.model.PlantModel` whose valves, supply and chamber obey the
    ``valve.*``, ``supply.*`` and ``chamber.*`` windows of ``schedule``.

    It answers everything the model does (by delegation); ``step`` integrates the effective
    flows and ``effective_valves`` says what they are. It remembers when each commanded valve
    last changed (a slow valve needs that), from the commands ``step`` is given: the loop holds
    each command from the state's time, so a new command starts at ``state.t_s``.
    """

    def __init__(self, model: PlantModel, schedule: FaultSchedule):
        self.model = model
        self.windows = schedule.of("valve.", "supply.", "chamber.").windows
        self._reset()

    def __getattr__(self, name: str):
        return getattr(self.model, name)

    def _reset(self) -> None:
        self._command = (False, False)
        self._since = (-math.inf, -math.inf)

    def initial_state(self) -> PlantState:
        self._reset()
        return self.model.initial_state()

    def _note(self, fill: bool, vent: bool, t_s: float) -> tuple[float, float]:
        """When each valve's command ``(fill, vent)`` at ``t_s`` began, without remembering."""
        (was_fill, was_vent), (fill_since, vent_since) = self._command, self._since
        return (fill_since if fill == was_fill else t_s, vent_since if vent == was_vent else t_s)

    def effective_valves(self, t_s: float, fill: bool, vent: bool) -> tuple[float, float]:
        """The effective flow fractions at ``t_s`` of the command ``(fill, vent)`` (a command
        the plant has not been stepped with yet counts as given at ``t_s``)."""
        fill_since, vent_since = self._note(bool(fill), bool(vent), t_s)
        return effective_valves(self.windows, t_s, bool(fill), bool(vent), fill_since,
                                vent_since)

    def _breaks(self, t0: float, t1: float) -> list[float]:
        """The moments inside ``(t0, t1)`` at which an effective flow may change."""
        out = set()
        fill_since, vent_since = self._since
        fill, vent = self._command
        for w in self.windows:
            out.add(w.start_s)
            if w.end_s is not None:
                out.add(w.end_s)
            if w.kind == "valve.slow":
                out.add(fill_since + w.params["open_delay_s" if fill else "close_delay_s"])
                out.add(vent_since + w.params["open_delay_s" if vent else "close_delay_s"])
        return sorted(t for t in out if t0 < t < t1)

    def step(self, state: PlantState, fill: bool, vent: bool, dt_s: float) -> PlantState:
        """``dt_s`` of the plant with the valves commanded ``(fill, vent)``, their effective
        flows held constant between the moments they change."""
        if dt_s <= 0.0:
            return state
        fill, vent = bool(fill), bool(vent)
        t0 = state.t_s
        self._since = self._note(fill, vent, t0)
        self._command = (fill, vent)
        t1 = t0 + dt_s
        edges = [t0, *self._breaks(t0, t1), t1]
        model = self.model
        fill_since, vent_since = self._since
        for a, b in itertools.pairwise(edges):
            f, v = effective_valves(self.windows, 0.5 * (a + b), fill, vent, fill_since,
                                    vent_since)
            state = model.step(state, f, v, b - a)
        return state._replace(t_s=t1)  # the sum of the pieces may miss t1 by an ulp


def wrap_plant(model: PlantModel, schedule: FaultSchedule) -> PlantModel | FaultyPlant:
    """``model`` itself when no plant fault is scheduled, else a :class:`FaultyPlant`."""
    if not schedule.of("valve.", "supply.", "chamber."):
        return model
    return FaultyPlant(model, schedule)
