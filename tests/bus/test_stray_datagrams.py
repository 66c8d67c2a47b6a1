"""A stray datagram on the group is one bad frame, not a broken bus.

Each test runs in a private network namespace holding only loopback: a plain UDP socket there
sends ``b"x"`` (no msgpack frame) to the bench's group, as a careless or hostile node on the
group would, while a bench, its stub and a watcher run. Every such datagram raises in
python-can's ``recv`` once; the next call works. On edf1828 (before this) the first one marked the
bench's bus dead for the rest of the run ("the bus failed", blamed on the controller) and ended
``hil watch``'s receiver, after which it froze and reported pass.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import textwrap

import can
import pytest

from tests.judged import QUICK_STEP

pytestmark = pytest.mark.netns

GROUP = "239.74.163.160"
PORT = 43113


def _hil(netns: str, *args: str) -> subprocess.Popen:
    return subprocess.Popen(
        ["ip", "netns", "exec", netns, sys.executable, "-m", "hil", *args],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _strays(netns: str, period_s: float, *, count: int | None = None) -> subprocess.Popen:
    """A process in ``netns`` sending ``b"x"`` to the group every ``period_s`` (``count``
    times, else until killed); it prints how many it sent when it ends."""
    script = textwrap.dedent(f"""
        import signal, socket, sys, time
        sent = 0
        def done(*_):
            print(sent, flush=True)
            sys.exit(0)
        signal.signal(signal.SIGTERM, done)
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 0)
        print("ready", flush=True)
        while {count!r} is None or sent < {count!r}:
            s.sendto(b"x", ("{GROUP}", {PORT}))
            sent += 1
            time.sleep({period_s!r})
        done()
    """)
    process = subprocess.Popen(["ip", "netns", "exec", netns, sys.executable, "-c", script],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert process.stdout.readline().strip() == "ready"
    return process


def _stop(process: subprocess.Popen) -> int:
    process.terminate()
    out, _ = process.communicate(timeout=10)
    return int(out.split()[-1])


def _run_with_strays(netns, out, *args) -> tuple[dict, int, str]:
    strays = _strays(netns, 0.02)
    try:
        run = _hil(netns, "run", "--controller", "kf", "--deadband", "2.5", "--bus",
                   f"udp_multicast:{GROUP}", "--out", str(out), "--no-dashboard", *args)
        stdout, stderr = run.communicate(timeout=180)
    finally:
        sent = _stop(strays)
    assert "Traceback" not in stderr, stderr
    return json.loads((out / "report.json").read_text()), sent, stdout + stderr


def test_a_fast_run_counts_stray_datagrams_and_passes(netns, tmp_path):
    # A step that judges the controller (record.longest_judged_hold_s), so the run can pass.
    report, sent, said = _run_with_strays(netns, tmp_path / "fast", "--scenario",
                                          str(QUICK_STEP))
    bus = report["bus"]
    errors = bus["rejected"].get("bus_errors", 0)
    # Every stray the bench's socket received was one bus error, counted and survived.
    assert 1 <= errors <= sent, (errors, sent)
    assert report["controller_failures"] == [], said
    assert report["verdict"] == "pass", said
    checks = {c["name"]: c for c in report["checks"]}
    assert checks["timing.missed_replies"]["value"] == 0
    assert f"bus_errors: {errors}" in checks["bus.rejected_frames"]["detail"]
    assert report["samples"] == 160


def test_a_real_time_run_counts_stray_datagrams_and_is_judged_as_normal(netns, tmp_path):
    # A step that judges the controller, 6 s after it with the limit lowered on purpose: this
    # is about the strays.
    report, sent, said = _run_with_strays(netns, tmp_path / "rt", "--realtime", "--scenario",
                                          str(QUICK_STEP), "--duration", "6.5", "--limit",
                                          "record.longest_judged_hold_s=5")
    errors = report["bus"]["rejected"].get("bus_errors", 0)
    assert 100 <= errors <= sent, (errors, sent)  # a stray every 20 ms for 6.5 s
    assert report["controller_failures"] == [], said
    checks = {c["name"]: c for c in report["checks"]}
    assert checks["timing.missed_replies"]["value"] == 0, said
    assert checks["controller.failures"]["outcome"] == "pass"
    # A loaded machine may make the bench itself late (inconclusive); never a fail.
    assert report["verdict"] in ("pass", "inconclusive"), said
    # Inconclusive only for the bench's own lateness: that check is the one that may fail.
    failed = {name for name, c in checks.items() if c["outcome"] == "fail"}
    assert failed <= {"timing.bench_schedule_error_p99_us"}, (failed, said)


def test_hil_watch_counts_stray_datagrams_and_keeps_receiving(netns, tmp_path):
    out = tmp_path / "watched"
    # Stopped with Ctrl-C once the run is over, not after a fixed time: a loaded machine took
    # longer to start the run than a 12 s watch lasted (it saw 3.7 s of the 6 s run). 120 s
    # only bounds a watch that never gets the signal.
    watch = _hil(netns, "watch", "--bus", f"udp_multicast:{GROUP}", "--duration", "120",
                 "--no-dashboard", "--log", str(tmp_path / "watch.blf"))
    strays = None
    try:
        assert watch.stdout.readline().startswith("hil watch:")
        strays = _strays(netns, 0.05)
        run = _hil(netns, "run", "--controller", "kf", "--deadband", "2.5", "--bus",
                   f"udp_multicast:{GROUP}", "--realtime", "--duration", "6",
                   "--out", str(out), "--no-dashboard")
        run_out, run_err = run.communicate(timeout=120)
        assert "Traceback" not in run_err, run_err
        sent = _stop(strays)
        strays = None
        watch.send_signal(signal.SIGINT)
        said, err = watch.communicate(timeout=60)
    finally:
        for process in (watch, strays):
            if process is not None and process.poll() is None:
                process.kill()
                process.wait(timeout=10)
    assert "Traceback" not in err, err
    report = json.loads((out / "report.json").read_text())
    # The watcher saw the whole run: every frame the bench logged (the watcher's log holds the
    # same frames), not the few before the first stray.
    logged = sum(1 for _ in can.LogReader(str(out / "bus.blf")))
    watched = sum(1 for _ in can.LogReader(str(tmp_path / "watch.blf")))
    assert watched == logged, said
    errors = int(said.split("bus_errors: ")[1].split()[0].rstrip(",)"))
    assert 50 <= errors <= sent, said  # a stray every 50 ms for the 6 s run, at least
    assert "receiver stopped" not in said
    assert watch.returncode == {"pass": 0, "inconclusive": 2}[report["verdict"]], said + run_out


def test_hil_watch_whose_bus_stays_broken_stops_and_does_not_pass(netns, tmp_path):
    # A passing run seen whole, then nothing on the group but strays, 1 ms apart: the watcher
    # takes the bus as broken, stops at once and cannot pass on what it saw before.
    out = tmp_path / "watched"
    watch = _hil(netns, "watch", "--bus", f"udp_multicast:{GROUP}", "--duration", "60",
                 "--no-dashboard")
    try:
        assert watch.stdout.readline().startswith("hil watch:")
        run = _hil(netns, "run", "--controller", "kf", "--deadband", "2.5", "--bus",
                   f"udp_multicast:{GROUP}", "--realtime", "--duration", "4",
                   "--out", str(out), "--no-dashboard")
        run.communicate(timeout=120)
        strays = _strays(netns, 0.001, count=3000)
        said, err = watch.communicate(timeout=30)  # long before its 60 s
        _stop(strays)
    finally:
        if watch.poll() is None:
            watch.kill()
            watch.wait(timeout=10)
    assert "Traceback" not in err, err
    assert "hil watch: the receiver stopped: the bus stayed broken" in " ".join(said.split())
    assert watch.returncode == 2, said  # inconclusive, never 0
    assert "verdict: inconclusive" in said
