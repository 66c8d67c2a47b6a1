"""docs/writing-hil-tests.md's example is the suite's own test, and it runs from a new file."""

from __future__ import annotations

from pathlib import Path

from conftest import docs_example, run

pytest_plugins = ["pytester"]

EXAMPLE = Path(__file__).resolve().parents[1] / "hil" / "test_example_from_docs.py"


def test_the_docs_example_is_tests_hil_test_example_from_docs():
    source = EXAMPLE.read_text()
    body = source[source.index('"""', 3) + 3:].lstrip("\n")  # after the module docstring
    assert body == docs_example()


def test_the_docs_example_passes_from_a_new_file(pytester):
    pytester.makepyfile(test_my_controller=docs_example())
    run(pytester).assert_outcomes(passed=1)
