"""Helpers shared by the vcan tests (plain functions and classes, not fixtures): receiving,
and the firmware stub as a child process."""

from __future__ import annotations

import contextlib
import os
import select
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import can

# Generous: the guest runs under qemu software emulation, about 6x slower than the host.
# Receives return as soon as a frame arrives, so this only costs time when a test fails.
RECV_TIMEOUT = 5.0
# How long "nothing more arrives" is watched for.
QUIET_WINDOW = 0.5
# Python starts ~6x slower in the guest; the stub imports python-can, cantools and numpy.
STARTUP_TIMEOUT_S = 180.0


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


class Stub:
    """``python -m firmware_stub ...`` as a child process, its stdout read line by line."""

    def __init__(self, args: list[str], stderr_path):
        self._stderr_path = stderr_path
        self._stderr = open(stderr_path, "wb")  # noqa: SIM115 - closed in close()
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "firmware_stub", *args],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=self._stderr,
        )
        self._buffer = b""
        self.ready = ""  # its "firmware-stub ready ..." line, once read

    def readline(self, timeout: float) -> str:
        fd = self.proc.stdout.fileno()
        end = time.monotonic() + timeout
        while b"\n" not in self._buffer:
            ready, _, _ = select.select([fd], [], [], max(0.0, end - time.monotonic()))
            if not ready:
                raise AssertionError(f"firmware-stub printed no line in {timeout} s")
            chunk = os.read(fd, 4096)
            if not chunk:
                raise AssertionError(f"firmware-stub exited early: {self.stderr()}")
            self._buffer += chunk
        line, _, self._buffer = self._buffer.partition(b"\n")
        return line.decode()

    def stderr(self) -> str:
        self._stderr.flush()
        with open(self._stderr_path, "rb") as f:
            return f.read().decode(errors="replace")

    def stop(self, timeout: float = 30.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            self.proc.wait(timeout)
        return self.proc.returncode

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)
        self.proc.stdout.close()
        self._stderr.close()


@contextlib.contextmanager
def running_stub(args: list[str], stderr_path: Path,
                 startup_timeout_s: float = STARTUP_TIMEOUT_S) -> Iterator[Stub]:
    """``python -m firmware_stub ARGS`` once it has said it is ready; killed after."""
    child = Stub(args, stderr_path)
    try:
        child.ready = child.readline(startup_timeout_s)
        assert child.ready.startswith("firmware-stub ready"), child.ready
        yield child
    finally:
        child.close()
