"""Fixtures for tests that need a real SocketCAN ``vcan0``.

The host kernel of our machines has no SocketCAN (``AF_CAN`` fails with errno 97), so these
tests skip there and run in the guest-kernel CI stage (``ci/vcan-stage.sh``, ``make test-vcan``),
which boots a Debian kernel under qemu, creates ``vcan0`` and sets ``VBS_REQUIRE_VCAN=1``: with
that set, a missing ``vcan0`` is an error, never a quiet skip.
"""

from __future__ import annotations

import errno
import os
from collections.abc import Callable, Iterator

import can
import pytest

CHANNEL = os.environ.get("VBS_VCAN_CHANNEL", "vcan0")
SKIP_REASON = f"no SocketCAN {CHANNEL} here: run `make test-vcan` (guest kernel)"


def _probe(channel: str) -> str | None:
    """None if a socketcan bus on ``channel`` opens, else why not."""
    try:
        bus = can.Bus(interface="socketcan", channel=channel)
    except OSError as error:
        known = {
            errno.EAFNOSUPPORT: "kernel has no AF_CAN",
            errno.ENODEV: f"no interface {channel}",
        }
        why = known.get(error.errno, f"{type(error).__name__}: {error}")
        return f"{SKIP_REASON} ({why})"
    bus.shutdown()
    return None


@pytest.fixture(scope="session")
def vcan_channel() -> str:
    """The SocketCAN channel name, or skip (fail, in the guest stage) when it is not there."""
    reason = _probe(CHANNEL)
    if reason is not None:
        if os.environ.get("VBS_REQUIRE_VCAN") == "1":
            pytest.fail(f"VBS_REQUIRE_VCAN=1 but {reason}", pytrace=False)
        pytest.skip(reason)
    return CHANNEL


BusFactory = Callable[..., can.BusABC]


@pytest.fixture
def make_bus(vcan_channel: str) -> Iterator[BusFactory]:
    """Open socketcan buses on vcan0 (keyword arguments go to ``can.Bus``); all are shut down."""
    opened: list[can.BusABC] = []

    def factory(**kwargs: object) -> can.BusABC:
        bus = can.Bus(interface="socketcan", channel=vcan_channel, **kwargs)
        opened.append(bus)
        return bus

    yield factory
    for bus in reversed(opened):
        bus.shutdown()
