"""Helpers for the plugin's own tests, which run pytest inside pytest with ``pytester``.

``pytester`` itself is enabled by ``pytest_plugins = ["pytester"]`` in each test module: pytest
refuses ``pytest_plugins`` in a conftest that is not at the root of the run (``make test`` runs
``pytest`` from the repository root), and a test module may declare it.
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from pathlib import Path

DOCS = Path(__file__).resolve().parents[2] / "docs" / "writing-hil-tests.md"


def docs_example() -> str:
    """The complete example of ``docs/writing-hil-tests.md``: its first python block."""
    text = DOCS.read_text()
    section = text[text.index("## A complete example"):]
    start = section.index("```python\n") + len("```python\n")
    return section[start:section.index("```", start)]


def failing_docs_example() -> str:
    """The example with the controller that breaks it (the doc's own failure)."""
    example = docs_example()
    assert example.count('controller="kf"') == 1
    return example.replace('controller="kf"', 'controller="ma"')


def junit_properties(path: Path) -> dict[str, dict[str, str]]:
    """testcase name -> {property name: value} of a JUnit XML file."""
    tree = ET.parse(path)
    out = {}
    for case in tree.iter("testcase"):
        out[case.get("name")] = {p.get("name"): p.get("value") for p in case.iter("property")}
    return out


def check_property(properties: dict[str, str], name: str, run: int = 1) -> dict:
    """A check of a test's JUnit properties: its own property in full (failed, not judged),
    or ``{"name", "value", "outcome"}`` from the run's compact ``passed`` or ``info`` line."""
    prefix = "hil" if run == 1 else f"hil[{run}]"
    if f"{prefix}:{name}" in properties:
        return json.loads(properties[f"{prefix}:{name}"])
    for line, outcome in (("passed", "pass"), ("info", "info")):
        for item in properties.get(f"{prefix}:{line}", "").split("; "):
            check, _, value = item.rpartition("=")
            if check == name:
                return {"name": name, "value": float(value), "outcome": outcome}
    raise KeyError(f"no check {name!r} of run {run} in {sorted(properties)}")


#: Inner runs leave out the plugins that have nothing to do with the bench: pytester restores
#: ``sys.modules`` after each run, so hypothesis' terminal summary would import its internals
#: again (about 1 s) every time.
QUIET = ("-p", "no:hypothesispytest", "-p", "no:benchmark", "-p", "no:cacheprovider")


def run(pytester, *args):
    """``pytester.runpytest`` (in process) without the unrelated plugins."""
    return pytester.runpytest(*QUIET, *args)
