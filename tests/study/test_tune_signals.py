"""``hil tune`` stopped by SIGTERM (what a CI runner sends) as by Ctrl-C: its workers stop, the
batches that finished are printed and written to --json, and it exits 143 with a clear line."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

from helpers.procs import alive, children


def test_sigterm_stops_tune_and_its_workers_and_keeps_what_finished(tmp_path):
    out = tmp_path / "tune.json"
    proc = subprocess.Popen(
        [sys.executable, "-m", "hil", "tune", "--controller", "kf", "--duration", "60",
         "--workers", "2", "--json", str(out)], cwd=tmp_path, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)
    try:
        for line in proc.stdout:  # the header, then a line per batch
            if "passed" in line:
                break
        workers = children(proc.pid)
        proc.send_signal(signal.SIGTERM)
        sent = time.monotonic()
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert time.monotonic() - sent < 30  # a batch of ten one-minute runs, not the budget
    assert proc.returncode == 143, (proc.returncode, stderr)
    assert "Traceback" not in stderr
    assert "interrupted after" in stdout and "SIGTERM" in stderr
    summary = json.loads(out.read_text())
    assert summary["interrupted"] is True and summary["cases_used"] >= 10
    assert workers  # the pool was up: its processes must not outlive the command
    deadline = time.monotonic() + 10
    while any(alive(w) for w in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    left = [w for w in workers if alive(w)]
    for w in left:
        os.kill(w, signal.SIGKILL)
    assert not left, "worker processes outlived hil tune"
