"""How much time the host took from this process: the test-side twin of the bench's self-check.

A real-time test that judges its own lateness (a replay's pacing, say) cannot tell a slow pacer
from a host that kept it off the CPU, unless it asks the kernel. :class:`HostTime` reads, at the
start and the end of a stretch, every thread's run-queue wait (``/proc/self/task/*/schedstat``,
the time it was ready to run and not running) and the CPUs' steal time (``/proc/stat``, what the
hypervisor gave to other guests). What they add up to bounds how late the host alone can have
made any one frame: lateness beyond the limit by more than that is the code's own.
"""

from __future__ import annotations

import os
from pathlib import Path


def _run_delay_s() -> dict[str, float]:
    out = {}
    for task in Path("/proc/self/task").iterdir():
        try:
            out[task.name] = int((task / "schedstat").read_text().split()[1]) / 1e9
        except (OSError, IndexError, ValueError):
            continue  # the thread ended between the listing and the read
    return out


def _steal_s() -> float:
    fields = Path("/proc/stat").read_text().splitlines()[0].split()
    return int(fields[8]) / os.sysconf("SC_CLK_TCK") if len(fields) > 8 else 0.0


class HostTime:
    """``start()``, the stretch, ``stop()``; then :attr:`taken_s`. Threads that live through
    both reads are counted (start and stop it while the stretch's threads are running)."""

    def __init__(self) -> None:
        self._delay: dict[str, float] = {}
        self._steal = 0.0
        self.taken_s = 0.0

    def start(self) -> HostTime:
        self._delay, self._steal = _run_delay_s(), _steal_s()
        return self

    def stop(self) -> float:
        """The seconds the host took: run-queue waits of this process's threads plus the
        steal time of all CPUs since :meth:`start` (an upper bound on any one stall)."""
        now = _run_delay_s()
        waited = sum(now[t] - self._delay[t] for t in now.keys() & self._delay.keys())
        self.taken_s = waited + max(_steal_s() - self._steal, 0.0)
        return self.taken_s
