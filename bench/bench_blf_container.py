"""The bus log's BLF writer: CPU a frame, the longest waits of the thread that logs (a container
compressed on it, the loop's), and the file's size, for python-can's writer (128 KiB and the
bench's 32 KiB containers, ``hil.runner.recorder.BLF_CONTAINER_BYTES``) against the bench's
:class:`~hil.runner.recorder.BusLogBLF` (zlib level 6 and 1, compressing on the logging thread
or on its own), side by side in one run, interleaved.

"Stall" is the median of the k longest ``on_message_received`` calls, k the file's number of
containers: with compression on the logging thread those are the compressions; without, what
is left (a shared machine's preemptions show in the single worst, so it is not the figure).

Usage: ``.venv/bin/python bench/bench_blf_container.py [--frames 100000] [--rounds 5]``
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import can

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))


def _writer(kind: str, path: Path) -> can.io.BaseIOHandler:
    from hil.runner.recorder import BLF_CONTAINER_BYTES, BusLogBLF

    if kind == "python-can 128 KiB":
        return can.BLFWriter(str(path))
    if kind == "python-can 32 KiB":
        writer = can.BLFWriter(str(path))
    else:
        level = 1 if "level 1" in kind else -1
        writer = BusLogBLF(str(path), compression_level=level,
                           compress_in_thread="thread" in kind)
    writer.max_container_size = BLF_CONTAINER_BYTES
    return writer


#: The last is the recorder's (BLF_COMPRESSION_LEVEL, compress_in_thread).
KINDS = ("python-can 128 KiB", "python-can 32 KiB", "BusLogBLF level 6",
         "BusLogBLF level 6, thread", "BusLogBLF level 1", "BusLogBLF level 1, thread")


def frames(n: int) -> list[can.Message]:
    """A run's traffic: LoadCell and ValveCmd in turn, 8 bytes each, on the log's channel."""
    out = []
    for i in range(n):
        msg = can.Message(timestamp=i * 0.05, arbitration_id=0x100 + i % 2, is_rx=bool(i % 2),
                          data=bytes((i % 256, i // 256 % 256, 3, 0, 0, i % 7, 1, 2)),
                          is_extended_id=False)
        msg.channel = 0
        out.append(msg)
    return out


def one(kind: str, messages: list[can.Message],
        folder: Path) -> tuple[float, float, float, int, int]:
    """(CPU us a frame, of it on the logging thread, stall in ms, file bytes, containers)."""
    path = folder / f"{kind.replace(' ', '_').replace(',', '')}.blf"
    waits = []
    start_cpu, start_thread = time.process_time(), time.thread_time()
    writer = _writer(kind, path)
    clock = time.perf_counter
    for msg in messages:
        start = clock()
        writer.on_message_received(msg)
        waits.append(clock() - start)
    writer.stop()
    cpu, logging = time.process_time() - start_cpu, time.thread_time() - start_thread
    containers = sum(1 for _ in _containers(path))
    waits.sort()
    stall = statistics.median(waits[-max(containers, 1):])
    n = len(messages)
    return cpu / n * 1e6, logging / n * 1e6, stall * 1e3, path.stat().st_size, containers


def _containers(path: Path):
    import struct

    data = path.read_bytes()
    offset = struct.unpack_from("<I", data, 4)[0]
    while offset + 16 <= len(data):
        _, _, _, size, kind = struct.unpack_from("<4sHHII", data, offset)
        if kind == 10:  # LOG_CONTAINER
            yield offset
        offset += size + size % 4


def main() -> int:
    from machine import describe

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=100_000)
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    print(describe())
    messages = frames(args.frames)
    got: dict[str, list[tuple[float, float, float, int, int]]] = {k: [] for k in KINDS}
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(args.rounds):  # interleaved, so all see the same load
            for kind in KINDS:
                got[kind].append(one(kind, messages, Path(tmp)))
        same = [list(can.LogReader(str(Path(tmp) / f"{k.replace(' ', '_').replace(',', '')}"
                                                    ".blf"))) for k in (KINDS[1], KINDS[-1])]
    identical = [(m.timestamp, m.arbitration_id, bytes(m.data), m.is_rx) for m in same[0]] == [
        (m.timestamp, m.arbitration_id, bytes(m.data), m.is_rx) for m in same[1]]
    base = statistics.median(r[0] for r in got[KINDS[1]])
    print(f"{args.frames:,} frames, median of {args.rounds} rounds:")
    for kind in KINDS:
        cpu, logging, stall = (statistics.median(r[i] for r in got[kind]) for i in range(3))
        size, containers = got[kind][-1][3], got[kind][-1][4]
        print(f"  {kind:27s} {cpu:5.2f} us CPU a frame ({base / cpu:4.2f}x; {logging:5.2f} on "
              f"the logging thread), stall {stall:6.3f} ms, file {size:>9,} B "
              f"({containers} containers)")
    print(f"frames read back identical (python-can 32 KiB vs the recorder's): {identical}")
    return 0 if identical else 1


if __name__ == "__main__":
    sys.exit(main())
