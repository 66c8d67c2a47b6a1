"""Capture under flood: does every frame of a saturated bus reach the log?

In a throwaway network namespace holding only loopback (root), a separate flooding process
sends ``--rate`` frames per second (8,000: a 1 Mbit/s bus's worth) on udp_multicast for
``--seconds``, each on ID 0x7F0 carrying its own sequence number; meanwhile, in another process:

- ``watch``: ``hil watch --log flood.blf --no-dashboard`` on that group;
- ``bench``: a real-time ``hil run`` (KF stub as a process on the same group, 10 Hz) writing its
  bus log, which records every frame the bench received that is not its own.

Afterwards the log is read back with python-can: frames sent vs flood frames logged (distinct
sequence numbers), against what the receiver itself said it dropped (``hil watch``'s "N frames
were dropped" line, ``report.json``'s ``bus.receive_dropped``; :mod:`hil.bus.drops`): a loss the
receiver did not report is "unreported" and must be 0. For the bench run also its own schedule
(lateness p99), missed replies and verdict.

Usage: ``.venv/bin/python bench/bench_flood.py [--rate 8000] [--seconds 60] [--mode watch,bench]
[--hogs N]``; ``--hogs N`` runs N CPU-bound processes beside the receiver (a machine under load).
A before figure: ``git archive REV | tar -x -C /tmp/before`` and run this script with
``PYTHONPATH=/tmp/before`` (the receiver is then that revision's ``hil``).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from netns import private_namespace  # noqa: E402 (after the path it is found on)

GROUP = "239.74.163.11"
FLOOD_ID = 0x7F0
HIL = str(Path(sys.executable).with_name("hil"))


def flood(rate: float, seconds: float) -> None:
    """Send ``rate`` frames a second on absolute deadlines (a burst each millisecond)."""
    import can

    from hil.bus import open_bus

    bus = open_bus(f"udp_multicast:{GROUP}")
    per_ms = rate / 1000.0
    sent = 0
    start = time.perf_counter()
    try:
        while True:
            now = time.perf_counter() - start
            if now >= seconds:
                break
            due = int(now * 1000.0 * per_ms) + 1
            while sent < due:
                bus.send(can.Message(arbitration_id=FLOOD_ID, data=sent.to_bytes(8, "little"),
                                     is_extended_id=False))
                sent += 1
            time.sleep(0.0005)
    finally:
        bus.shutdown()
    print(json.dumps({"sent": sent, "seconds": time.perf_counter() - start}))


def _logged(path: Path) -> tuple[int, set[int]]:
    import can

    seqs = set()
    frames = 0
    for msg in can.LogReader(str(path)):
        if msg.arbitration_id == FLOOD_ID:
            frames += 1
            seqs.add(int.from_bytes(bytes(msg.data), "little"))
    return frames, seqs


def _gaps(seqs: set[int], sent: int) -> str:
    """Where the lost frames were: the first few runs of missing sequence numbers."""
    runs, start = [], None
    for seq in range(sent + 1):
        if seq < sent and seq not in seqs:
            start = seq if start is None else start
        elif start is not None:
            runs.append(f"{start}-{seq - 1}")
            start = None
    return ", ".join(runs[:4]) + (f" (+{len(runs) - 4} more)" if len(runs) > 4 else "")


def one(mode: str, rate: float, seconds: float, hogs: int = 0) -> dict:
    hogging: list[subprocess.Popen] = []
    try:
        with private_namespace("hil-flood") as name:
            prefix = ["ip", "netns", "exec", name]
            with tempfile.TemporaryDirectory() as tmp:
                if mode == "watch":
                    log = Path(tmp) / "flood.blf"
                    argv = [HIL, "watch", "--bus", f"udp_multicast:{GROUP}", "--no-dashboard",
                            "--duration", str(seconds + 4), "--log", str(log)]
                else:
                    log = Path(tmp) / "run" / "bus.blf"
                    argv = [HIL, "run", "--realtime", "--no-dashboard", "--bus",
                            # 20 s over: the run's first line comes some seconds into it (the
                            # stub's start), and a flood that outlasts the run loses its end.
                            f"udp_multicast:{GROUP}", "--duration", str(seconds + 20), "--out",
                            str(Path(tmp) / "run")]
                # CPU-bound processes beside it, as other work on a shared machine (ended by pid).
                hogging.extend(subprocess.Popen([sys.executable, "-c", "while True: pass"])
                               for _ in range(hogs))
                # Unbuffered: its first line must come when it is printed, not 8 kB later (the
                # run's "t=" line came seconds late, the flood outlasted the run, and its last
                # frames, sent after the run had ended, counted as lost).
                receiver = subprocess.Popen([*prefix, *argv], stdout=subprocess.PIPE,
                                            stderr=subprocess.STDOUT, text=True,
                                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
                # Flood only once the receiver's socket is open (its first line; a run's first
                # sample), or the frames sent before it are lost to it and to no count at all.
                marker = "hil watch:" if mode == "watch" else "t="
                head = []
                while not (line := receiver.stdout.readline()).startswith(marker):
                    head.append(line)
                    if not line:
                        raise RuntimeError(f"{mode}: the receiver ended first: {''.join(head)}")
                time.sleep(0.5)
                sender = subprocess.run([*prefix, sys.executable, __file__, "--flood", "--rate",
                                         str(rate), "--seconds", str(seconds)],
                                        capture_output=True, text=True, timeout=seconds + 60)
                sent = json.loads(sender.stdout.strip().splitlines()[-1])
                out, _ = receiver.communicate(timeout=seconds + 120)
                _end(hogging)
                frames, seqs = _logged(log)
                distinct = len(seqs)
                said = re.search(r"hil watch: (\d+) frames were dropped", out)
                figures = {"mode": mode, "sent": sent["sent"], "send_s": sent["seconds"],
                           "logged": frames, "distinct": distinct, "exit": receiver.returncode,
                           "dropped": int(said.group(1)) if said else 0,
                           "gaps": _gaps(seqs, sent["sent"]),
                           "tail": out.strip().splitlines()[-3:]}
                if mode == "bench":
                    report = json.loads((Path(tmp) / "run" / "report.json").read_text())
                    checks = {c["name"]: c for c in report["checks"]}
                    figures["lateness_p99_us"] = checks["timing.bench_schedule_error_p99_us"][
                        "value"]
                    figures["missed"] = checks["timing.missed_replies"]["value"]
                    figures["missed_bench_late"] = checks["timing.missed_while_bench_late"]["value"]
                    figures["verdict"] = report["verdict"]
                    figures["dropped"] = report["bus"].get("receive_dropped")
                return figures
    finally:
        _end(hogging)


def _end(processes: list[subprocess.Popen]) -> None:
    while processes:
        process = processes.pop()
        process.kill()
        process.wait()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rate", type=float, default=8000.0)
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--mode", default="watch,bench")
    parser.add_argument("--hogs", type=int, default=0,
                        help="CPU-bound processes to run beside the receiver (a loaded machine)")
    parser.add_argument("--flood", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.flood:
        flood(args.rate, args.seconds)
        return 0
    if os.geteuid() != 0:
        print("skipped: needs root for a private network namespace")
        return 0
    from machine import describe

    from hil.bus import multicast

    # An older hil (PYTHONPATH=its tree, for a before figure) asks for Linux's default.
    asked = getattr(multicast, "RECEIVE_BUFFER_BYTES", None)
    rmem_max = int(Path("/proc/sys/net/core/rmem_max").read_text())
    print(describe(), f"load average {os.getloadavg()[0]:.1f}; receive queue asked "
          f"{asked or 'the default'} B, net.core.rmem_max {rmem_max} B (granted twice the "
          "smaller)")
    for mode in args.mode.split(","):
        f = one(mode, args.rate, args.seconds, args.hogs)
        lost = f["sent"] - f["distinct"]
        line = (f"{mode}: sent {f['sent']} in {f['send_s']:.1f} s "
                f"({f['sent'] / f['send_s']:.0f}/s), logged {f['logged']} "
                f"({f['distinct']} distinct): lost {lost}; the receiver reported "
                f"{f['dropped']} dropped, unreported {lost - (f['dropped'] or 0)}"
                + (f" (missing: {f['gaps']})" if lost else ""))
        if mode == "bench":
            line += (f"; bench lateness p99 {f['lateness_p99_us']:.1f} µs, missed replies "
                     f"{f['missed']:g} + {f['missed_bench_late']:g} while late; verdict "
                     f"{f['verdict']}")
        print(line, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
