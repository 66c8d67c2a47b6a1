"""Wall-clock scheduling for the real-time loop: absolute deadlines, priority, no GC pauses."""

from __future__ import annotations

import contextlib
import gc
import os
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


def configure_realtime(*, priority: int = 50, cpu: int | None = None) -> list[str]:
    """Ask the OS for SCHED_FIFO and pin to one CPU where it allows; return what happened,
    one sentence per attempt, so the report can say so."""
    notes = []
    if hasattr(os, "sched_setscheduler"):
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            notes.append(f"SCHED_FIFO priority {priority}")
        except (PermissionError, OSError) as error:
            notes.append(f"SCHED_FIFO refused by the OS ({error.strerror or error}); "
                         "running at normal priority")
    else:
        notes.append("no SCHED_FIFO on this OS; running at normal priority")
    if hasattr(os, "sched_setaffinity"):
        try:
            cpus = sorted(os.sched_getaffinity(0))
            target = cpus[-1] if cpu is None else cpu
            os.sched_setaffinity(0, {target})
            notes.append(f"pinned to CPU {target}")
        except OSError as error:
            notes.append(f"CPU affinity refused ({error.strerror or error})")
    return notes


def restore_scheduling() -> None:
    """Back to normal priority and all CPUs (after a real-time run in a long-lived process)."""
    with contextlib.suppress(AttributeError, OSError):
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    with contextlib.suppress(AttributeError, OSError):
        os.sched_setaffinity(0, range(os.cpu_count() or 1))


@contextlib.contextmanager
def gc_paused() -> Iterator[None]:
    """Keep the cyclic garbage collector out of the loop: collect once, freeze, disable."""
    was_enabled = gc.isenabled()
    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        yield
    finally:
        gc.unfreeze()
        if was_enabled:
            gc.enable()
