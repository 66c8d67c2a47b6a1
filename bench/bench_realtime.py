"""Real time at 1 kHz (and 100 Hz) with the stub out of process, over udp_multicast in a private
network namespace, beside python-can's ``send_periodic`` on the same bus.

Everything runs inside a throwaway namespace holding only loopback (root; the traffic never
leaves it): the bench (``run_bench`` with ``--bus udp_multicast:...``, which starts the firmware
stub as a process on that bus; the loop gets SCHED_FIFO and the last CPU), a ``send_periodic``
process sending an unused ID at the same period, and an observer process that takes the
kernel's receive timestamps of both streams, so both interval errors are measured alike.

Variants: ``free`` (the stub where the OS puts it), ``pinned`` (the stub pinned to the first
CPU, away from the loop's), ``pinned-fifo`` (and SCHED_FIFO, one below the loop's).

Per run: bench lateness p50/p99/max (its own send time against each deadline), the interval
error p99 of the bench's LoadCell stream and of ``send_periodic``'s, replies missed by the
controller and in windows the bench was late for, and the verdict.

Usage: ``.venv/bin/python bench/bench_realtime.py [--rate 1000] [--seconds 60] [--runs 3]
[--variants free,pinned]``
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from netns import private_namespace  # noqa: E402 (after the path it is found on)

GROUP = "239.74.163.9"
PERIODIC_ID = 0x7F0


def _stub_pids() -> list[int]:
    """This process's children that run the firmware stub."""
    out = []
    for task in os.listdir("/proc/self/task"):
        try:
            children = Path(f"/proc/self/task/{task}/children").read_text().split()
        except OSError:
            continue
        for pid in map(int, children):
            try:
                cmd = Path(f"/proc/{pid}/cmdline").read_bytes()
            except OSError:
                continue
            if b"firmware_stub" in cmd:
                out.append(pid)
    return out


def bench_run(rate_hz: float, seconds: float, variant: str) -> dict:
    """Inside the namespace: one real-time run, the stub placed as ``variant`` says."""
    from bench_loop import _profile_at

    from hil.runner.run import RunOptions, run_bench

    cpus = sorted(os.sched_getaffinity(0))
    placed: list[str] = []

    def place(loop) -> None:
        for pid in _stub_pids():
            if variant.startswith("pinned") and len(cpus) > 1:
                os.sched_setaffinity(pid, {cpus[0]})
                placed.append(f"stub {pid} on CPU {cpus[0]}")
            if variant == "pinned-fifo":
                for tid in os.listdir(f"/proc/{pid}/task"):
                    os.sched_setscheduler(int(tid), os.SCHED_FIFO, os.sched_param(49))
                placed.append("stub SCHED_FIFO 49")

    with tempfile.TemporaryDirectory() as tmp:
        profile = _profile_at(rate_hz, Path(tmp))
        result = run_bench(RunOptions(controller="kf", deadband_lbf=2.5, fast=False,
                                      bus=f"udp_multicast:{GROUP}", plant=str(profile),
                                      duration_s=seconds), on_loop=place)
    record = result.loop.record
    own = np.abs(record.schedule_error_s) * 1e6
    return {
        "lateness_p50_us": float(np.median(own)),
        "lateness_p99_us": float(np.percentile(own, 99)),
        "lateness_max_us": float(own.max()),
        "missed": result.check("timing.missed_replies").value,
        "missed_bench_late": result.check("timing.missed_while_bench_late").value,
        "samples": record.samples,
        "verdict": result.verdict.value,
        "failures": [m.name for m in result.failures()],
        "scheduling": result.report["scheduling"] + placed,
    }


def periodic(rate_hz: float, seconds: float) -> None:
    import can

    from hil.bus import open_bus

    bus = open_bus(f"udp_multicast:{GROUP}")
    try:
        task = bus.send_periodic(can.Message(arbitration_id=PERIODIC_ID, data=bytes(8),
                                             is_extended_id=False), 1.0 / rate_hz)
        time.sleep(seconds)
        task.stop()
    finally:
        bus.shutdown()


def observe(seconds: float, out: str) -> None:
    from hil.bus import open_bus
    from hil.protocol import LoadCell, load_codec

    loadcell = load_codec().frame_id(LoadCell)
    stamps: dict[int, list[float]] = {loadcell: [], PERIODIC_ID: []}
    bus = open_bus(f"udp_multicast:{GROUP}")
    end = time.monotonic() + seconds
    try:
        while time.monotonic() < end:
            msg = bus.recv(timeout=0.1)
            if msg is not None and msg.arbitration_id in stamps:
                stamps[msg.arbitration_id].append(msg.timestamp)
    finally:
        bus.shutdown()
    Path(out).write_text(json.dumps({str(k): v for k, v in stamps.items()}))


def _interval_p99_us(stamps: list[float], period_s: float) -> float:
    if len(stamps) < 20:
        return float("nan")
    error = np.abs(np.diff(np.asarray(stamps)) - period_s) * 1e6
    return float(np.percentile(error[10:], 99))


def one(rate_hz: float, seconds: float, variant: str) -> dict:
    """A namespace, the observer and send_periodic in it, then the bench run in it."""
    from hil.protocol import LoadCell, load_codec

    procs = []
    try:
        with private_namespace("hil-rt") as name:
            inside = ["ip", "netns", "exec", name, sys.executable, __file__]
            with tempfile.NamedTemporaryFile(suffix=".json") as stamps_file:
                procs.append(subprocess.Popen([*inside, "--observe", stamps_file.name,
                                               "--seconds", str(seconds + 8)]))
                procs.append(subprocess.Popen([*inside, "--periodic", "--rate", str(rate_hz),
                                               "--seconds", str(seconds + 6)]))
                time.sleep(1.0)
                run = subprocess.run([*inside, "--bench-run", variant, "--rate", str(rate_hz),
                                      "--seconds", str(seconds)], capture_output=True, text=True,
                                     timeout=seconds + 120)
                if run.returncode:
                    raise RuntimeError(run.stderr[-2000:])
                figures = json.loads(run.stdout.strip().splitlines()[-1])
                for proc in procs:
                    proc.wait(timeout=seconds + 30)
                stamps = json.loads(Path(stamps_file.name).read_text())
            period = 1.0 / rate_hz
            figures["bench_interval_p99_us"] = _interval_p99_us(
                stamps[str(load_codec().frame_id(LoadCell))], period)
            figures["periodic_interval_p99_us"] = _interval_p99_us(stamps[str(PERIODIC_ID)], period)
            return figures
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.kill()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rate", type=float, default=1000.0)
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--variants", default="free,pinned")
    parser.add_argument("--bench-run", help=argparse.SUPPRESS)
    parser.add_argument("--periodic", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--observe", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.bench_run:
        print(json.dumps(bench_run(args.rate, args.seconds, args.bench_run)))
        return 0
    if args.periodic:
        periodic(args.rate, args.seconds)
        return 0
    if args.observe:
        observe(args.seconds, args.observe)
        return 0
    if os.geteuid() != 0:
        print("skipped: needs root for a private network namespace")
        return 0
    from machine import describe

    print(describe(), f"load average {os.getloadavg()[0]:.1f}")
    print("| rate | stub | run | bench lateness p50 / p99 / max µs | bench interval p99 µs | "
          "send_periodic interval p99 µs | missed (controller + bench late) | verdict |")
    print("|---|---|---|---|---|---|---|---|")
    for variant in args.variants.split(","):
        for i in range(args.runs):
            f = one(args.rate, args.seconds, variant)
            print(f"| {args.rate:g} Hz, {args.seconds:g} s | {variant} | {i + 1} | "
                  f"{f['lateness_p50_us']:.1f} / {f['lateness_p99_us']:.1f} / "
                  f"{f['lateness_max_us']:.0f} | {f['bench_interval_p99_us']:.1f} | "
                  f"{f['periodic_interval_p99_us']:.1f} | {f['missed']:g} + "
                  f"{f['missed_bench_late']:g} of {f['samples']} | {f['verdict']} "
                  f"({', '.join(f['failures']) or 'none failed'}) |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
