"""The plugin's own hooks: implement them in a ``conftest.py`` to adapt the bench to a suite."""

from __future__ import annotations

import pytest


@pytest.hookspec(firstresult=True)
def pytest_hil_limits(
    item: pytest.Item, scenario: str, controller: str, deadband_lbf: float | None
) -> dict[str, float] | None:
    """Limit overrides (check name -> bound) for one ``hil_run`` of ``item``.

    They apply over the defaults and the scenario's ``[limits]``; the test's own ``limits=``
    apply over them. The first implementation that returns a dict wins (``firstresult``), so a
    conftest nearer the test takes precedence; return None to leave the decision to others.

    Example, a bench whose board sends its heartbeat every 2 s::

        def pytest_hil_limits(item, scenario, controller, deadband_lbf):
            if controller == "external":
                return {"timing.heartbeat_period_max_s": 2.5}
            return None
    """


@pytest.hookspec
def pytest_hil_prepare_controller(item: pytest.Item, bus: str | None) -> None:
    """Called before each ``hil_run`` and ``hil_link`` against an external controller.

    A board keeps its state from one test to the next (its estimate, its counter). Before this
    hook the plugin has left the bus silent for longer than the controller's watchdog (0.5 s,
    ``fixtures/vbs.dbc``), so the board resynchronises on the next LoadCell counter (the
    firmware stub also restarts its estimator then; a board may not). Implement this hook in the
    bench's conftest to power-cycle or reset the board (a relay, a debug probe, restarting a
    process)::

        def pytest_hil_prepare_controller(item, bus):
            relay.power_cycle("vbs-board")
            time.sleep(2.0)  # until its first ControllerStatus
    """
