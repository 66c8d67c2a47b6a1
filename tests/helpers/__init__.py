"""Helpers shared by tests in several folders (``tests/`` is on the path: ``tests/conftest.py``
puts it there), each defined once: ``from helpers.procs import alive``."""
