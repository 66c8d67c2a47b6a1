"""The bus log's BLF container size: the longest single write (a container compressed on the
writer's thread, the loop's) and the file's size, python-can's 128 KiB against the bench's
32 KiB (``hil.runner.recorder.BLF_CONTAINER_BYTES``), side by side in one run.

Usage: ``.venv/bin/python bench/bench_blf_container.py [--frames 100000]``
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import can

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))


def one(size: int, frames: int, folder: Path) -> tuple[float, int]:
    """The worst write in ms and the file's bytes for ``frames`` 8-byte frames."""
    path = folder / f"c{size}.blf"
    writer = can.BLFWriter(str(path))
    writer.max_container_size = size
    msg = can.Message(arbitration_id=0x100, data=bytes(range(8)))
    worst = 0.0
    for i in range(frames):
        msg.timestamp = i * 0.001
        start = time.perf_counter()
        writer.on_message_received(msg)
        worst = max(worst, time.perf_counter() - start)
    writer.stop()
    return worst * 1e3, path.stat().st_size


def main() -> int:
    from machine import describe

    from hil.runner.recorder import BLF_CONTAINER_BYTES

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=100_000)
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    print(describe())
    sizes = (128 * 1024, BLF_CONTAINER_BYTES)
    worst = {s: [] for s in sizes}
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(args.rounds):  # interleaved, so both see the same load
            for size in sizes:
                worst[size].append(one(size, args.frames, Path(tmp))[0])
            print("  ".join(f"{s // 1024} KiB: worst {worst[s][-1]:.2f} ms" for s in sizes))
        files = {s: one(s, args.frames, Path(tmp))[1] for s in sizes}
    for s in sizes:
        w = sorted(worst[s])
        print(f"{s // 1024:>3} KiB containers: worst write median {w[len(w) // 2]:.2f} ms "
              f"(of {args.rounds} rounds of {args.frames} frames), file {files[s]:,} B "
              f"({files[s] / files[sizes[0]]:.2f}x)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
