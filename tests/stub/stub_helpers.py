"""Helpers for the firmware-stub tests: the bench end of a bus, and the stub as a process."""

from __future__ import annotations

import time

import can

from firmware_stub.controllers import KalmanEstimator
from hil.protocol import ControllerStatus, LoadCell, ValveCmd, load_codec

CODEC = load_codec()


def kf_warmup_samples() -> int:
    """Samples the stub's Kalman controller takes before it may open a valve (its filter
    converging): 39 with the paper's tuning."""
    kf, n = KalmanEstimator(), 0
    while not kf.converged:
        kf.update(0.0)
        n += 1
    return n


class BenchSide:
    """The bench end of a bus: sends frames, collects what the stub answers."""

    def __init__(self, bus: can.BusABC):
        self.bus = bus
        self.counter = 0

    def send(self, frame_or_msg) -> None:
        msg = frame_or_msg if isinstance(frame_or_msg, can.Message) else CODEC.encode(frame_or_msg)
        self.bus.send(msg)

    def frames(self, duration_s: float) -> list:
        """Every decodable frame received within ``duration_s``."""
        out, end = [], time.monotonic() + duration_s
        while (left := end - time.monotonic()) > 0:
            msg = self.bus.recv(left)
            if msg is not None and CODEC.frame_type(msg.arbitration_id) in (
                ValveCmd,
                ControllerStatus,
            ):
                out.append(CODEC.decode(msg))
        return out

    def exchange(self, frame: LoadCell, timeout: float = 2.0) -> tuple[ValveCmd, list]:
        """Send one LoadCell; return its ValveCmd and the other frames that came first."""
        self.send(frame)
        before, end = [], time.monotonic() + timeout
        while (left := end - time.monotonic()) > 0:
            msg = self.bus.recv(left)
            if msg is None:
                break
            decoded = CODEC.decode(msg)
            if isinstance(decoded, ValveCmd):
                return decoded, before
            before.append(decoded)
        raise AssertionError(f"no ValveCmd for {frame} within {timeout} s (got {before})")

    def step(self, force_lbf: float, **flags) -> tuple[ValveCmd, list]:
        """The next LoadCell in sequence."""
        reply = self.exchange(LoadCell(force_lbf=force_lbf, counter=self.counter, **flags))
        self.counter = (self.counter + 1) & 0xFF
        return reply

    def expect_silence(self, duration_s: float) -> None:
        got = [f for f in self.frames(duration_s) if isinstance(f, ValveCmd)]
        assert not got, f"unexpected ValveCmd: {got}"


# --- the stub as a separate process ---------------------------------------------------------


class StubProcess:
    """``python -m firmware_stub ...`` as a child; read its stdout lines with a timeout."""

    def __init__(self, args: list[str], *, prefix: list[str] | None = None, stderr_path=None):
        import subprocess
        import sys

        self._stderr = open(stderr_path, "w+b") if stderr_path else subprocess.DEVNULL  # noqa: SIM115
        self.proc = subprocess.Popen(
            [*(prefix or []), sys.executable, "-m", "firmware_stub", *args],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=self._stderr,
        )
        self._out = b""

    def readline(self, timeout: float = 10.0) -> str:
        """One line of stdout; our own buffer, as select() cannot see into a BufferedReader's."""
        import os
        import select

        fd = self.proc.stdout.fileno()
        end = time.monotonic() + timeout
        while b"\n" not in self._out:
            ready, _, _ = select.select([fd], [], [], max(0.0, end - time.monotonic()))
            if not ready:
                raise AssertionError(f"firmware-stub printed no line within {timeout} s")
            chunk = os.read(fd, 4096)
            if not chunk:
                raise AssertionError(f"firmware-stub exited early: {self.stderr()}")
            self._out += chunk
        line, _, self._out = self._out.partition(b"\n")
        return line.decode()

    def stderr(self) -> str:
        if self._stderr is None or isinstance(self._stderr, int):
            return ""
        self._stderr.seek(0)
        return self._stderr.read().decode(errors="replace")

    def stop(self, sig=None, timeout: float = 5.0) -> int:
        import signal
        import subprocess

        if self.proc.poll() is None:
            self.proc.send_signal(sig or signal.SIGTERM)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout)
        return self.proc.returncode

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(5)
        self.proc.stdout.close()
        if not isinstance(self._stderr, int):
            self._stderr.close()
