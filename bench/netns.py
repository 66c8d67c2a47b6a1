"""A private network namespace for the benchmarks that put traffic on udp_multicast.

The one place the bench scripts make one (``tests/conftest.py``'s ``netns`` fixture does the same
for the tests): loopback up with multicast and the IPv4 multicast route on it, and nothing else,
checked before anything is sent (no traffic leaves it), deleted afterwards whatever happened.
"""

from __future__ import annotations

import contextlib
import subprocess
import uuid
from collections.abc import Iterator


def ip(*args: str) -> str:
    """``ip ARGS``; its output (raises on failure)."""
    return subprocess.run(["ip", *args], check=True, capture_output=True, text=True,
                          timeout=30).stdout


@contextlib.contextmanager
def private_namespace(prefix: str) -> Iterator[str]:
    """A new namespace named ``PREFIX-<random>`` holding only ``lo``; its name."""
    name = f"{prefix}-{uuid.uuid4().hex[:8]}"
    ip("netns", "add", name)
    try:
        ip("-n", name, "link", "set", "lo", "up")
        ip("-n", name, "link", "set", "lo", "multicast", "on")
        ip("-n", name, "route", "add", "224.0.0.0/4", "dev", "lo")
        links = ip("-n", name, "-o", "link")
        if [line.split(":")[1].strip() for line in links.splitlines()] != ["lo"]:
            raise RuntimeError(f"namespace {name} has links other than lo: {links}")
        yield name
    finally:
        subprocess.run(["ip", "netns", "del", name], capture_output=True, timeout=30)
