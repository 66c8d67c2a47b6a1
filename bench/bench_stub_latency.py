"""Stub reply latency: LoadCell sent -> its ValveCmd received, in lock-step, per transport.

    .venv/bin/python bench/bench_stub_latency.py [--frames 3000] [--only virtual,slcan,udp]

- ``echo``: the baseline: python-can's virtual bus with a bare echo thread instead of the stub
  (what a thread round trip costs on this machine right now; the stub's own cost is the rest).
- ``virtual``: python-can's in-process bus, the stub on a thread of this process.
- ``slcan``: the stub as a separate process (``python -m firmware_stub --slcan-pty``), this side
  on python-can's slcan driver over pyserial.
- ``udp``: the stub as a separate process on ``udp_multicast``, both sides inside a private
  network namespace holding only loopback (needs root, ``ip`` and msgpack; skipped otherwise).

Each transport gets 100 warm-up round trips, then ``--frames`` timed ones. The bench steps
simulated time in lock-step on these replies at 10 Hz, so ``rate / 10`` is the best real-time
factor the transport allows with nothing else running.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import select
import shutil
import subprocess
import sys
import time
import uuid
from pathlib import Path

import can

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "bench"))

from machine import describe  # noqa: E402

from hil.bus import open_bus  # noqa: E402
from hil.protocol import LoadCell, ValveCmd, load_codec  # noqa: E402

GROUP = "239.74.163.2"
WARMUP = 100
STUB_ARGS = ["--controller", "kf", "--setpoint", "0", "--deadband", "1.25"]


def round_trips(bus: can.BusABC, frames: int, reply_id: int | None = None) -> list[float]:
    """Lock-step LoadCell -> ValveCmd; the latencies in seconds (warm-up excluded)."""
    codec = load_codec()
    valve_id = codec.frame_id(ValveCmd) if reply_id is None else reply_id
    out = []
    for k in range(WARMUP + frames):
        counter = k & 0xFF
        msg = codec.encode(LoadCell(force_lbf=(k % 50) - 25.0, counter=counter))
        started = time.perf_counter()
        bus.send(msg)
        while True:
            reply = bus.recv(2.0)
            if reply is None:
                raise RuntimeError(f"no ValveCmd for LoadCell counter {counter} within 2 s")
            if reply.arbitration_id == valve_id:
                break
        elapsed = time.perf_counter() - started
        if reply_id is None and reply.data[2] != counter:
            raise RuntimeError(f"ValveCmd echoes {reply.data[2]}, expected {counter}")
        if k >= WARMUP:
            out.append(elapsed)
    return out


def summary(latencies: list[float]) -> dict:
    ordered = sorted(latencies)
    n = len(ordered)
    return {
        "n": n,
        "p50_us": ordered[n // 2] * 1e6,
        "p99_us": ordered[min(n - 1, int(n * 0.99))] * 1e6,
        "max_us": ordered[-1] * 1e6,
        "rate_per_s": n / sum(ordered),
    }


def _spawn_stub(args: list[str], prefix: list[str] | None = None) -> subprocess.Popen:
    return subprocess.Popen(
        [*(prefix or []), sys.executable, "-m", "firmware_stub", *args, *STUB_ARGS],
        cwd=REPO,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
    )


def _readline(proc: subprocess.Popen, buffer: bytearray, timeout: float = 15.0) -> str:
    fd = proc.stdout.fileno()
    end = time.monotonic() + timeout
    while b"\n" not in buffer:
        ready, _, _ = select.select([fd], [], [], max(0.0, end - time.monotonic()))
        chunk = os.read(fd, 4096) if ready else b""
        if not chunk:
            raise RuntimeError("firmware-stub did not start")
        buffer += chunk
    line, _, rest = bytes(buffer).partition(b"\n")
    buffer[:] = rest
    return line.decode()


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)


def bench_echo(frames: int) -> dict:
    import threading

    channel = f"bench-{uuid.uuid4().hex[:8]}"
    echo_bus = can.Bus(interface="virtual", channel=channel)
    bench_bus = can.Bus(interface="virtual", channel=channel)
    done = threading.Event()

    def echo() -> None:
        while not done.is_set():
            msg = echo_bus.recv(0.05)
            if msg is not None:
                echo_bus.send(msg)

    thread = threading.Thread(target=echo, daemon=True)
    thread.start()
    try:
        return summary(round_trips(bench_bus, frames, reply_id=load_codec().frame_id(LoadCell)))
    finally:
        done.set()
        thread.join()
        echo_bus.shutdown()
        bench_bus.shutdown()


def bench_virtual(frames: int) -> dict:
    from firmware_stub.node import ControllerNode

    channel = f"bench-{uuid.uuid4().hex[:8]}"
    stub_bus = can.Bus(interface="virtual", channel=channel)
    bench_bus = can.Bus(interface="virtual", channel=channel)
    node = ControllerNode(stub_bus, controller="kf", setpoint_lbf=0.0).start()
    try:
        return summary(round_trips(bench_bus, frames))
    finally:
        node.stop()
        stub_bus.shutdown()
        bench_bus.shutdown()


def bench_slcan(frames: int) -> dict:
    proc = _spawn_stub(["--slcan-pty"])
    try:
        buffer = bytearray()
        path = _readline(proc, buffer).removeprefix("slcan device: ")
        _readline(proc, buffer)  # ready
        bus = open_bus(f"slcan:{path}@500000")
        try:
            return summary(round_trips(bus, frames))
        finally:
            bus.shutdown()
    finally:
        _stop(proc)


def _udp_unavailable() -> str | None:
    if os.geteuid() != 0:
        return "needs root for a network namespace"
    if shutil.which("ip") is None:
        return "no `ip` command"
    if importlib.util.find_spec("msgpack") is None:
        return "python-can's udp_multicast needs msgpack (pip install 'python-can[multicast]')"
    return None


def bench_udp(frames: int) -> dict:
    """Run the stub and a driver (this script, --udp-driver) inside a throwaway netns."""
    name = f"hil-bench-{uuid.uuid4().hex[:8]}"

    def ip(*args: str) -> None:
        subprocess.run(["ip", *args], check=True, capture_output=True, timeout=30)

    ip("netns", "add", name)
    try:
        ip("-n", name, "link", "set", "lo", "up")
        ip("-n", name, "link", "set", "lo", "multicast", "on")
        ip("-n", name, "route", "add", "224.0.0.0/4", "dev", "lo")
        prefix = ["ip", "netns", "exec", name]
        proc = _spawn_stub(["--bus", f"udp_multicast:{GROUP}"], prefix)
        try:
            _readline(proc, bytearray())  # ready
            result = subprocess.run(
                [*prefix, sys.executable, __file__, "--udp-driver", "--frames", str(frames)],
                capture_output=True,
                text=True,
                timeout=600,
                check=True,
            )
            return json.loads(result.stdout)
        finally:
            _stop(proc)
    finally:
        subprocess.run(["ip", "netns", "del", name], capture_output=True, timeout=30)


def udp_driver(frames: int) -> None:
    bus = open_bus(f"udp_multicast:{GROUP}")
    try:
        json.dump(summary(round_trips(bus, frames)), sys.stdout)
    finally:
        bus.shutdown()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=3000)
    parser.add_argument("--only", default="echo,virtual,slcan,udp")
    parser.add_argument("--udp-driver", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.udp_driver:
        udp_driver(args.frames)
        return

    print(f"machine: {describe()}")
    print("load average (1, 5, 15 min): {:.2f} {:.2f} {:.2f}".format(*os.getloadavg()))
    print(f"{args.frames} lock-step round trips each, after {WARMUP} warm-up")
    print(f"{'transport':<34}{'p50 us':>9}{'p99 us':>9}{'max us':>10}{'rate/s':>9}{'x RT':>7}")
    runs = {
        "echo": ("virtual echo, no stub (baseline)", bench_echo, None),
        "virtual": ("virtual (stub on a thread)", bench_virtual, None),
        "slcan": ("slcan pty (stub process)", bench_slcan, None),
        "udp": ("udp_multicast netns (stub process)", bench_udp, _udp_unavailable),
    }
    for key in args.only.split(","):
        label, run, unavailable = runs[key]
        reason = unavailable() if unavailable else None
        if reason:
            print(f"{label:<34}skipped: {reason}")
            continue
        s = run(args.frames)
        print(
            f"{label:<34}{s['p50_us']:>9.0f}{s['p99_us']:>9.0f}{s['max_us']:>10.0f}"
            f"{s['rate_per_s']:>9.0f}{s['rate_per_s'] / 10:>7.0f}"
        )


if __name__ == "__main__":
    main()
