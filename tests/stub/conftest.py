"""Fixtures for the firmware-stub tests: a virtual bus pair with a node, and stub processes."""

from __future__ import annotations

import uuid
from collections.abc import Iterator

import can
import pytest
from stub_helpers import BenchSide, StubProcess

from firmware_stub.node import ControllerNode


@pytest.fixture
def channel() -> str:
    return f"stub-test-{uuid.uuid4().hex[:8]}"


@pytest.fixture
def bench_and_node(channel) -> Iterator:
    """A factory: start a ControllerNode on a virtual bus; get (BenchSide, node). All cleaned up."""
    started = []

    def make(**node_kwargs) -> tuple[BenchSide, ControllerNode]:
        stub_bus = can.Bus(interface="virtual", channel=channel)
        bench_bus = can.Bus(interface="virtual", channel=channel)
        node = ControllerNode(stub_bus, **node_kwargs).start()
        started.append((node, stub_bus, bench_bus))
        return BenchSide(bench_bus), node

    yield make
    for node, stub_bus, bench_bus in started:
        node.stop()
        assert not node.is_running()
        stub_bus.shutdown()
        bench_bus.shutdown()


@pytest.fixture
def spawn_stub(tmp_path) -> Iterator:
    """A factory for StubProcess; every child is killed at the end, whatever happened."""
    children: list[StubProcess] = []

    def spawn(args: list[str], **kwargs) -> StubProcess:
        child = StubProcess(args, stderr_path=tmp_path / f"stub-{len(children)}.err", **kwargs)
        children.append(child)
        return child

    yield spawn
    for child in children:
        child.close()
