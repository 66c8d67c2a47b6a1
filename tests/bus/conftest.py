"""A private network namespace holding nothing but loopback, for the udp_multicast tests."""

from __future__ import annotations

import importlib.util
import os
import shutil
import subprocess
import uuid
from collections.abc import Iterator

import pytest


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
    name = f"hil-bus-{uuid.uuid4().hex[:8]}"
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
