"""What `hil watch --log` costs per frame when it has the CPU: its receive path drained.

In a throwaway network namespace holding only loopback (root), 9,000 frames are queued on a
udp_multicast bus opened by ``open_bus`` (the bench's 8 MiB queue holds them all), then read:

- ``recv``: python-can's ``bus.recv`` alone (select, recvmsg, msgpack unpack, a Message);
- ``observer``: python-can's Notifier feeding the watch's ``BusObserver``;
- ``observer+blf``: the same and python-can's BLF writer, as ``hil watch --log x.blf`` does;
- ``observer+blf-thread``: the BLF writer on a thread of its own behind a queue;
- ``observer+recorder-blf``: the run recorder's BLF writer (``hil.runner.recorder.BusLogBLF``,
  32 KiB containers compressed at zlib level 1 on a thread of its own, one hand-off a
  container), each frame
  put on the log's channel first, as the bench's loop does;

and how long zlib takes to compress one 128 KiB BLF container of such frames.

Microseconds a frame, median of ``--rounds`` (interleaved), side by side in one run.

Usage: ``.venv/bin/python bench/bench_capture_path.py [--rounds 5]``
"""

from __future__ import annotations

import argparse
import os
import queue
import statistics
import struct
import subprocess
import sys
import tempfile
import threading
import time
import uuid
import zlib
from pathlib import Path

GROUP = "239.74.163.12"
FRAMES = 9000
MODES = ("recv", "observer", "observer+blf", "observer+blf-thread", "observer+recorder-blf")


class _OffThread:
    """A writer fed through a queue by the receive thread and run on a thread of its own."""

    def __init__(self, writer):
        import can

        self.writer = writer
        self.queue: queue.SimpleQueue = queue.SimpleQueue()
        self.thread = threading.Thread(target=self._main, daemon=True)
        self.thread.start()
        self.listener = type("Put", (can.Listener,), {
            "on_message_received": lambda _self, msg: self.queue.put(msg)})()

    def _main(self) -> None:
        write = self.writer.on_message_received
        while (msg := self.queue.get()) is not None:
            write(msg)

    def stop(self) -> None:
        self.queue.put(None)
        self.thread.join()
        self.writer.stop()


def _one(mode: str, rx, tx) -> float:
    import can

    from hil.observer import BusObserver

    for seq in range(FRAMES):
        tx.send(can.Message(arbitration_id=0x7F0, data=seq.to_bytes(8, "little"),
                            is_extended_id=False))
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        if mode == "recv":
            n = 0
            while rx.recv(0) is not None:
                n += 1
            assert n == FRAMES, n
            return (time.perf_counter() - start) / FRAMES * 1e6
        done = threading.Event()

        class Count(can.Listener):
            n = 0

            def on_message_received(self, msg):
                self.n += 1
                if self.n == FRAMES:
                    done.set()

        listeners = [BusObserver()]
        writer = off = None
        if mode == "observer+recorder-blf":
            from hil.runner.recorder import BLF_COMPRESSION_LEVEL, BLF_CONTAINER_BYTES, BusLogBLF

            writer = BusLogBLF(str(Path(tmp) / "x.blf"), compression_level=BLF_COMPRESSION_LEVEL,
                               compress_in_thread=True)
            writer.max_container_size = BLF_CONTAINER_BYTES

            class AsLogged(can.Listener):
                def on_message_received(self, msg, _write=writer.on_message_received):
                    msg.channel = 0  # hil.runner.loop.LOG_CHANNEL
                    _write(msg)

            listeners.append(AsLogged())
        elif mode != "observer":
            writer = can.Logger(str(Path(tmp) / "x.blf"))
            off = _OffThread(writer) if mode.endswith("thread") else None
            listeners.append(off.listener if off else writer)
        listeners.append(Count())
        start = time.perf_counter()
        notifier = can.Notifier(rx, listeners, timeout=0.1)
        assert done.wait(60), "not every frame came"
        elapsed = time.perf_counter() - start
        notifier.stop()
        if off is not None:
            off.stop()
        elif mode == "observer+recorder-blf":  # not a listener: the Notifier did not stop it
            writer.stop()
        return elapsed / FRAMES * 1e6


def inside(rounds: int) -> None:
    from hil.bus import open_bus

    rx = open_bus(f"udp_multicast:{GROUP}")
    tx = open_bus(f"udp_multicast:{GROUP}")
    try:
        got: dict[str, list[float]] = {mode: [] for mode in MODES}
        for _ in range(rounds):
            for mode in MODES:
                got[mode].append(_one(mode, rx, tx))
    finally:
        tx.shutdown()
        rx.shutdown()
    for mode in MODES:
        values = got[mode]
        print(f"{mode:22s} {statistics.median(values):6.1f} µs/frame median "
              f"(min {min(values):.1f}, max {max(values):.1f}; {rounds} rounds)")
    # What python-can's BLF writer does on the receiving thread whenever a 128 KiB container
    # fills (every 0.33 s of an 8,000 frames/s flood): zlib at its default level.
    container = b"".join(struct.pack("<QQQQQQ", i, 0x7F0, 8, i * 125_000, 0, i)
                         for i in range(128 * 1024 // 48))
    times = []
    for _ in range(20):
        start = time.perf_counter()
        zlib.compress(container, -1)
        times.append((time.perf_counter() - start) * 1e3)
    print(f"{'blf container zlib':22s} {statistics.median(times):6.2f} ms median "
          f"(max {max(times):.2f}; 20 times, 128 KiB)")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--inside", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.inside:
        inside(args.rounds)
        return 0
    if os.geteuid() != 0:
        print("skipped: needs root for a private network namespace")
        return 0
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from machine import describe

    print(describe(), f"load average {os.getloadavg()[0]:.1f}")
    name = f"hil-capture-{uuid.uuid4().hex[:8]}"

    def ip(*argv: str) -> None:
        subprocess.run(["ip", *argv], check=True, capture_output=True, timeout=30)

    ip("netns", "add", name)
    try:
        ip("-n", name, "link", "set", "lo", "up")
        ip("-n", name, "link", "set", "lo", "multicast", "on")
        ip("-n", name, "route", "add", "224.0.0.0/4", "dev", "lo")
        subprocess.run(["ip", "netns", "exec", name, sys.executable, __file__, "--inside",
                        "--rounds", str(args.rounds)], check=True, timeout=600)
    finally:
        subprocess.run(["ip", "netns", "del", name], capture_output=True, timeout=30)
    return 0


if __name__ == "__main__":
    sys.exit(main())
