"""Where the dashboard's threads run: out of a real-time loop's way (:func:`step_aside`)."""

from __future__ import annotations

import contextlib
import os
import threading


def step_aside() -> None:
    """Keep the calling (dashboard) thread out of a real-time loop's way.

    For a real-time run ``hil run`` gives every thread of the process the same SCHED_FIFO
    priority (they share one GIL: a thread at a lower priority, preempted while it holds the GIL,
    would stall the loop) and pins the loop to a core. At equal FIFO priority a dashboard drawing
    on that core would keep it until the frame is done, so a FIFO dashboard thread moves to the
    other cores; on one of those it only ever holds the GIL for the switch interval. The priority
    stays as ``hil run`` set it, for the reason above.

    In simulated time (not FIFO) the thread stays where it was started: ``hil run`` puts the loop
    and the stub on one core, and a dashboard beside them there costs the loop less than one
    pulling the GIL across cores (measured: ~4 % against ~8 % longer runs). Cheap enough to call
    on every frame.
    """
    if not hasattr(os, "sched_getscheduler"):
        return
    with contextlib.suppress(OSError, AttributeError):
        if os.sched_getscheduler(0) != os.SCHED_FIFO:
            return
        loop_cpus = os.sched_getaffinity(threading.main_thread().native_id)
        others = set(range(os.cpu_count() or 1)) - loop_cpus
        if others and os.sched_getaffinity(0) != others:
            os.sched_setaffinity(0, others)
