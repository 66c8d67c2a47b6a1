"""Receive helpers shared by the vcan tests (plain functions, not fixtures)."""

from __future__ import annotations

import time
from collections.abc import Callable

import can

# Generous: the guest runs under qemu software emulation, about 6x slower than the host.
# Receives return as soon as a frame arrives, so this only costs time when a test fails.
RECV_TIMEOUT = 5.0
# How long "nothing more arrives" is watched for.
QUIET_WINDOW = 0.5


def recv_all(bus: can.BusABC, quiet: float = QUIET_WINDOW) -> list[can.Message]:
    """Every frame that arrives until ``quiet`` seconds pass with none."""
    frames = []
    while (msg := bus.recv(timeout=quiet)) is not None:
        frames.append(msg)
    return frames


def recv_n(
    bus: can.BusABC,
    count: int,
    timeout: float = RECV_TIMEOUT,
    match: Callable[[can.Message], bool] = lambda _msg: True,
) -> list[can.Message]:
    """The first ``count`` frames that satisfy ``match``, waiting at most ``timeout`` in all."""
    deadline = time.monotonic() + timeout
    frames: list[can.Message] = []
    while len(frames) < count:
        left = deadline - time.monotonic()
        if left <= 0:
            break
        msg = bus.recv(timeout=left)
        if msg is not None and match(msg):
            frames.append(msg)
    return frames
