"""What a SIGKILL costs a real-time run's record: seconds of trace and bus log lost.

    .venv/bin/python bench/bench_sigkill.py [--runs 5] [--bus slcan-pty]

Each run is ``hil run --realtime`` into a folder that already holds a passing fast run; it is
SIGKILLed at a random moment 3-5 s into the run. Then, from the files alone: the verdict
``report.json`` shows, whether an old ``report.html`` is still there, the run time of the last
row of ``trace.csv`` and of the last LoadCell frame python-can reads from the bus log, and
whether a stub process outlived the bench. "Lost" is the run time at the kill minus the last
recorded time; the run time at the kill is taken from ``report.json``'s ``started_unix_s``,
written a moment before run time 0 (the bus and the stub come up in between), so the figure is
an upper bound.
"""

from __future__ import annotations

import argparse
import csv
import json
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import can

HIL = [sys.executable, "-m", "hil"]


def _stubs_of(pid: int) -> list[int]:
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            cmdline = (stat.parent / "cmdline").read_bytes()
        except OSError:
            continue
        if int(fields[1]) == pid and b"firmware_stub" in cmdline:
            found.append(int(stat.parent.name))
    return found


def _alive(pid: int) -> bool:
    try:
        return (Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z")
    except OSError:
        return False


def one(out: Path, bus: str | None, rng: random.Random) -> dict:
    subprocess.run([*HIL, "run", "--duration", "20", "--no-dashboard", "--out", str(out)],
                   capture_output=True, check=True)
    extra = ["--bus", bus] if bus else []
    started_unix = time.time()
    process = subprocess.Popen([*HIL, "run", "--realtime", "--no-dashboard", "--out", str(out),
                                *extra], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    # Until this run's report (the "incomplete" one) is in place; a bench from before there
    # was one (99ed43f) never writes it, and the process's start is then taken instead.
    while time.time() - started_unix < 5.0:
        try:
            report = json.loads((out / "report.json").read_text())
            if report.get("pid") == process.pid:
                started_unix = report["started_unix_s"]
                break
        except (OSError, ValueError):
            pass
        time.sleep(0.01)
    time.sleep(rng.uniform(3.0, 5.0))
    stubs = _stubs_of(process.pid)
    process.send_signal(signal.SIGKILL)
    killed_unix, killed = time.time(), time.monotonic()
    process.wait()
    while any(_alive(s) for s in stubs) and time.monotonic() - killed < 5:
        time.sleep(0.005)
    stub_gone_s = time.monotonic() - killed if stubs else None
    for pid in stubs:
        if _alive(pid):
            subprocess.run(["kill", "-9", str(pid)])
    at_kill = killed_unix - started_unix
    rows = list(csv.DictReader((out / "trace.csv").open()))
    try:
        loadcells = [m.timestamp for m in can.LogReader(str(out / "bus.blf"))
                     if m.arbitration_id == 0x100]
    except Exception:  # an empty BLF (no header yet) is no log python-can reads
        loadcells = []
    final = json.loads((out / "report.json").read_text())
    return {"at_kill_s": at_kill,
            "trace_lost_s": at_kill - (float(rows[-1]["t_s"]) if rows else 0.0),
            "bus_log_lost_s": at_kill - (loadcells[-1] if loadcells else 0.0),
            "verdict": final["verdict"], "old_html": (out / "report.html").exists(),
            "stub_gone_s": stub_gone_s}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--bus", help="e.g. slcan-pty (default: the in-process virtual bus)")
    parser.add_argument("--seed", type=int, default=0, help="for the kill moments")
    args = parser.parse_args()
    rng = random.Random(args.seed)
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.runs):
            results.append(one(Path(tmp) / str(i), args.bus, rng))
            r = results[-1]
            print(f"run {i}: killed {r['at_kill_s']:.2f} s in; lost at most "
                  f"{r['trace_lost_s']:.2f} s of trace.csv, {r['bus_log_lost_s']:.2f} s of "
                  f"bus.blf; report.json says {r['verdict']}; old report.html "
                  f"{'still there' if r['old_html'] else 'gone'}"
                  + (f"; stub gone {r['stub_gone_s']:.3f} s after the kill"
                     if r["stub_gone_s"] is not None else ""), flush=True)
    worst_trace = max(r["trace_lost_s"] for r in results)
    worst_log = max(r["bus_log_lost_s"] for r in results)
    print(f"worst of {len(results)}: {worst_trace:.2f} s of trace.csv, {worst_log:.2f} s of the "
          f"bus log; verdicts {sorted({r['verdict'] for r in results})}")


if __name__ == "__main__":
    main()
