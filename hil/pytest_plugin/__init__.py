"""The vbs-hil pytest plugin: HIL tests that read like the bench's own reports.

Loaded by pytest through the ``pytest11`` entry point ``vbs_hil`` (``pyproject.toml``), so every
``pytest`` run in an environment with ``vbs-hil`` installed has it. The parts:

- :mod:`~hil.pytest_plugin.options`: the ``hil`` option group and its ini settings;
- :mod:`~hil.pytest_plugin.fixtures`: ``hil_run``, ``hil_measure``, ``hil_link``, ``hil_bus``,
  ``hil_scenario``, ``hil_plant``, ``hil_options``;
- :mod:`~hil.pytest_plugin.hooks`: markers and skips, the report header, JUnit properties, the
  failure section and the terminal summary;
- :mod:`~hil.pytest_plugin.hookspec`: ``pytest_hil_limits`` for a conftest to adjust limits.

``docs/writing-hil-tests.md`` shows how to write a test with it.
"""

from hil.pytest_plugin.player import HilLink, Playback
from hil.pytest_plugin.result import CheckedMeasurement, HilResult

pytest_plugins = [
    "hil.pytest_plugin.options",
    "hil.pytest_plugin.hooks",
    "hil.pytest_plugin.fixtures",
]

__all__ = ["CheckedMeasurement", "HilLink", "HilResult", "Playback"]
