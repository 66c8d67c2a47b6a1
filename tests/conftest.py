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

import importlib.util
import os
import shutil
import subprocess
import uuid
from collections.abc import Iterator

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


# -- the wall-clock tests: make test's serial pass -------------------------------------------
#: Fixtures that make a test a wallclock one: a run in a private network namespace is a set of
#: real processes over udp_multicast, most of them in real time.
WALLCLOCK_FIXTURES = frozenset({"netns", "two_hosts"})


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Mark ``wallclock`` every test that uses a network namespace (docs/testing.md: ``make
    test`` runs the wallclock tests in a pass of their own, not beside an xdist worker)."""
    for item in items:
        if WALLCLOCK_FIXTURES & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.wallclock)


# -- private network namespaces (udp_multicast tests), one definition for every folder -------
def _why_not() -> str | None:
    if os.geteuid() != 0:
        return "creating a network namespace needs root"
    if shutil.which("ip") is None:
        return "no `ip` command (iproute2) to create a network namespace"
    if importlib.util.find_spec("msgpack") is None:
        return "python-can's udp_multicast needs msgpack: pip install 'python-can[multicast]'"
    return None


def _ip(*args: str) -> str:
    return subprocess.run(["ip", *args], check=True, capture_output=True, text=True,
                          timeout=30).stdout


@pytest.fixture
def netns() -> Iterator[str]:
    """The name of a new namespace with lo up and the IPv4 multicast route on it; deleted after."""
    reason = _why_not()
    if reason:
        pytest.skip(reason)
    name = f"hil-test-{uuid.uuid4().hex[:8]}"
    try:
        _ip("netns", "add", name)
    except subprocess.CalledProcessError as error:
        pytest.skip(f"cannot create a network namespace here: {error.stderr.strip()}")
    try:
        _ip("-n", name, "link", "set", "lo", "up")
        _ip("-n", name, "link", "set", "lo", "multicast", "on")
        _ip("-n", name, "route", "add", "224.0.0.0/4", "dev", "lo")
        links = _ip("-n", name, "-o", "link")
        assert [line.split(":")[1].strip() for line in links.splitlines()] == ["lo"]
        yield name
    finally:
        subprocess.run(["ip", "netns", "del", name], capture_output=True, timeout=30)


@pytest.fixture
def two_hosts() -> Iterator[tuple[str, str]]:
    """Two new namespaces joined by a veth pair (10.201.0.1 and .2), each with the IPv4
    multicast route on its end: two hosts on one private wire; deleted after."""
    reason = _why_not()
    if reason:
        pytest.skip(reason)
    tag = uuid.uuid4().hex[:6]
    names = (f"hil-a-{tag}", f"hil-b-{tag}")
    made = []
    try:
        for name in names:
            _ip("netns", "add", name)
            made.append(name)
            _ip("-n", name, "link", "set", "lo", "up")
        _ip("link", "add", f"va{tag}", "netns", names[0], "type", "veth", "peer", "name",
            f"vb{tag}", "netns", names[1])
        for name, dev, address in ((names[0], f"va{tag}", "10.201.0.1/24"),
                                   (names[1], f"vb{tag}", "10.201.0.2/24")):
            _ip("-n", name, "addr", "add", address, "dev", dev)
            _ip("-n", name, "link", "set", dev, "up")
            _ip("-n", name, "route", "add", "224.0.0.0/4", "dev", dev)
    except subprocess.CalledProcessError as error:
        for name in made:
            subprocess.run(["ip", "netns", "del", name], capture_output=True, timeout=30)
        pytest.skip(f"cannot make two namespaces joined by veth here: {error.stderr.strip()}")
    try:
        yield names
    finally:
        for name in made:
            subprocess.run(["ip", "netns", "del", name], capture_output=True, timeout=30)
