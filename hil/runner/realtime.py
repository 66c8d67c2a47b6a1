"""Wall-clock scheduling for the real-time loop: absolute deadlines, priority, no GC pauses."""

from __future__ import annotations

import contextlib
import gc
import os
import sys
import time
from collections.abc import Iterator


def sleep_until(deadline: float, *, spin_s: float = 0.002) -> float:
    """Wait until ``time.perf_counter()`` reaches ``deadline``; return the time it woke.

    Sleeps while more than ``spin_s`` is left (the OS wakes a sleeper up to ~0.1 ms late, more
    on a loaded machine), then spins the last part, which is accurate to about a microsecond.
    """
    while True:
        now = time.perf_counter()
        left = deadline - now
        if left <= 0:
            return now
        if left > spin_s:
            time.sleep(left - spin_s)


class Clock:
    """The wall clock the real-time loop reads and waits on: ``time.perf_counter``, ``time.sleep``
    and :func:`sleep_until`. The one seam where a test puts a clock of its own (a host stall
    injected at a chosen moment, deterministically, instead of a real sleep that races)."""

    now = staticmethod(time.perf_counter)
    sleep = staticmethod(time.sleep)

    def sleep_until(self, deadline: float, *, spin_s: float = 0.002) -> float:
        """Wait until ``now()`` reaches ``deadline``; return the time it woke."""
        return sleep_until(deadline, spin_s=spin_s)


#: The real one.
WALL_CLOCK = Clock()


#: The loop thread's CPUs before configure_realtime pinned it.
_affinity_before: set[int] | None = None


def _thread_ids() -> list[int]:
    try:
        return sorted(int(tid) for tid in os.listdir("/proc/self/task"))
    except OSError:
        return [0]


def configure_realtime(*, priority: int = 50, pin_cpu: int | None = None) -> list[str]:
    """Ask the OS for SCHED_FIFO for every thread of this process; return what happened, one
    sentence per attempt, so the report can say so.

    Every thread, not just the loop's: they share one GIL, and a normal-priority thread that
    holds it while preempted by another process would stall the real-time one (priority
    inversion through the GIL). Threads started later inherit the policy.
    """
    notes = []
    if not hasattr(os, "sched_setscheduler"):
        return ["no SCHED_FIFO on this OS; running at normal priority"]
    global _affinity_before
    if hasattr(os, "sched_getaffinity"):
        _affinity_before = os.sched_getaffinity(0)
    param = os.sched_param(priority)
    refused = None
    threads = _thread_ids()
    for tid in threads:
        try:
            os.sched_setscheduler(tid, os.SCHED_FIFO, param)
        except OSError as error:  # PermissionError without CAP_SYS_NICE
            refused = error
            break
    if refused is None:
        notes.append(f"SCHED_FIFO priority {priority} for all {len(threads)} threads")
    else:
        notes.append(f"SCHED_FIFO refused by the OS ({refused.strerror or refused}); "
                     "running at normal priority")
    if pin_cpu is not None and hasattr(os, "sched_setaffinity"):
        try:
            os.sched_setaffinity(0, {pin_cpu})
            notes.append(f"loop pinned to CPU {pin_cpu}")
        except OSError as error:
            notes.append(f"CPU affinity refused ({error.strerror or error})")
    return notes


#: Where a bench PC's user finds how to be granted real-time scheduling without being root.
GRANT_HINT = ("to grant it without root: an rtprio limit (/etc/security/limits.d), "
              "`setcap cap_sys_nice+ep` on the venv's python, or a systemd unit with "
              "LimitRTPRIO= (docs/real-board.md, 'Real-time scheduling')")


def refused(notes: list[str]) -> list[str]:
    """The notes of :func:`configure_realtime` that say the OS refused something: the run
    then goes on at normal priority, and its timing is less trustworthy than it could be."""
    return [note for note in notes if "refused" in note or note.startswith("no SCHED_FIFO")]


def restore_scheduling() -> None:
    """Back to normal priority and the CPUs this thread had before :func:`configure_realtime`
    (a long-lived process, pytest say, runs on after a real-time run)."""
    for tid in _thread_ids():
        with contextlib.suppress(AttributeError, OSError):
            os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
    if _affinity_before is not None:
        with contextlib.suppress(AttributeError, OSError):
            os.sched_setaffinity(0, _affinity_before)


@contextlib.contextmanager
def one_core() -> Iterator[None]:
    """Keep this thread, and the threads it starts meanwhile, on one core.

    For the simulated clock with the controller on a thread: the bench and the controller take
    turns, never run at once, and a hand-off between threads on two cores costs a cross-core
    wake-up each way. On one core the same run is about twice as fast (``bench/bench_loop.py``).
    A thread already on one core stays there (a sweep gives each worker its own); otherwise
    the core is picked by process id.
    """
    if not hasattr(os, "sched_setaffinity"):
        yield
        return
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) > 1:
        with contextlib.suppress(OSError):
            os.sched_setaffinity(0, {cpus[os.getpid() % len(cpus)]})
    try:
        yield
    finally:
        with contextlib.suppress(OSError):
            os.sched_setaffinity(0, cpus)


@contextlib.contextmanager
def short_gil_switch(interval_s: float = 0.00005) -> Iterator[None]:
    """Make other Python threads (the stub on the virtual bus, the dashboard) hand the GIL back
    within ``interval_s`` instead of the default 5 ms, so a deadline is not lost waiting for it."""
    previous = sys.getswitchinterval()
    sys.setswitchinterval(interval_s)
    try:
        yield
    finally:
        sys.setswitchinterval(previous)


@contextlib.contextmanager
def gc_paused(*, collect: bool = True) -> Iterator[None]:
    """Keep the cyclic garbage collector out of the loop: collect once, freeze, disable.

    ``collect=False`` (simulated time) only disables it: a full collection and freeze cost a
    fast run 7-15 ms, a tenth of the whole run, to spare it pauses that cannot make it late.
    """
    was_enabled = gc.isenabled()
    if collect:
        gc.collect()
        gc.freeze()
    gc.disable()
    try:
        yield
    finally:
        if collect:
            gc.unfreeze()
        if was_enabled:
            gc.enable()
