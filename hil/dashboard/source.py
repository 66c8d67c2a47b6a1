"""What the dashboard reads from the thing it shows: :class:`DashboardSource`.

Two classes satisfy it: :class:`hil.runner.loop.ClosedLoop` (``hil run``) and
:class:`hil.observer.BusObserver` (``hil watch``). Every member is read as a plain attribute,
never through ``getattr`` with a default: a source that lacks one (a renamed attribute, a new
source) is refused by :meth:`Dashboard.attach <hil.dashboard.Dashboard.attach>` with the names
it lacks, instead of silently showing a default.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Protocol, runtime_checkable

from hil.checks.builder import RecordBuilder
from hil.runner.loop import LoopOptions, Snapshot
from hil.scenarios import Scenario

__all__ = ["DashboardSource", "Snapshot", "missing_members"]


@runtime_checkable
class DashboardSource(Protocol):
    """A run or a bus as the dashboard reads it.

    Attributes:
        builder: the record so far (rows, valve events, heartbeats, failures); None before
            a run has started (a :class:`ClosedLoop` makes its builder in ``run()``).
        limits: check name → bound, what the live checks are judged by.
        scenario: the scenario being run, or None for a bus someone else drives.
        options: the loop's clock and timeouts, or None for a bus someone else drives.
        deadband_lbf: the run's deadband (NaN for a bus: the bus's own is in each snapshot).
        has_true_force: whether the plant's true force (and the cylinder) is known.
        description: what is watched, for the title of a source without a scenario.
        controller_rejected: frames the controller says it rejected, by kind (from its
            ControllerStatus; empty where nobody reads them).
    """

    builder: RecordBuilder | None
    limits: Mapping[str, float]
    scenario: Scenario | None
    options: LoopOptions | None
    deadband_lbf: float
    has_true_force: bool
    description: str
    controller_rejected: Mapping[str, int]

    def snapshot(self) -> Snapshot:
        """The latest state, built on the caller's thread without blocking the source."""
        ...


def missing_members(source: object) -> list[str]:
    """The members of :class:`DashboardSource` that ``source`` lacks (empty if none)."""
    members = [*DashboardSource.__annotations__, "snapshot"]
    return [name for name in members if not hasattr(source, name)]
