"""The whole suite: property tests that give the same answer on every run and every machine.

``make test`` on a fresh clone once went red on a hypothesis counterexample nobody had seen
before: random exploration belongs to a developer hunting bugs, not to the gate. So the suite
runs the ``repeatable`` profile unless ``--hypothesis-profile`` names another:

- ``repeatable`` (the default, in CI and locally): ``derandomize=True`` (the examples are a
  function of the test alone), no example database (nothing a previous run left behind changes
  what runs), no deadline and no ``too_slow`` health check (both are wall-clock judgements,
  which a shared two-core machine makes at random).
- ``explore``: random examples (1000 where a test sets no budget of its own), with the
  database in ``.hypothesis/``:
  ``pytest --hypothesis-profile explore tests/plant`` to look for new counterexamples. A
  counterexample found there becomes an ``@example`` of its test.

A test's own ``@settings(max_examples=...)`` still sets its budget.
"""

from __future__ import annotations

import pytest

REPEATABLE = "repeatable"
EXPLORE = "explore"


@pytest.hookimpl(tryfirst=True)  # before hypothesis' own, which loads --hypothesis-profile
def pytest_configure(config: pytest.Config) -> None:
    # Registered here, before any test module is imported: a @settings(...) takes the defaults
    # of the profile loaded when its module is imported. Skipped where the hypothesis plugin is
    # off (the guest-kernel vcan stage, the plugin's own pytester runs), which has no property
    # tests and no time to import hypothesis.
    if not config.pluginmanager.has_plugin("hypothesispytest"):
        return
    from hypothesis import HealthCheck, settings

    settings.register_profile(
        REPEATABLE, derandomize=True, database=None, deadline=None, print_blob=True,
        suppress_health_check=[HealthCheck.too_slow])
    settings.register_profile(
        EXPLORE, derandomize=False, max_examples=1000, deadline=None, print_blob=True,
        suppress_health_check=[HealthCheck.too_slow])
    if not config.getoption("hypothesis_profile", None):
        settings.load_profile(REPEATABLE)
