"""Faults of the controller seam: signals to the controller process the runner started.

The runner holds the controller under test (:mod:`hil.runner.controller`). Only a process the
bench started can be paused, killed or reset: the firmware stub as a process (any bus but the
in-process virtual one: ``slcan-pty``, ``udp_multicast:...``, ``socketcan:...``). The stub on a
thread shares the bench's process and an external controller is not the bench's to signal; both
are refused before the bus opens, with what to run instead.

:class:`ControllerFaults` acts at the run's time: the bus seam (:class:`hil.faults.bus.FaultBus`)
hands it the run time of every frame the bench sends, so a window starts and ends on the sample
it names, in either clock.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading

from hil.errors import ConfigError
from hil.faults.catalogue import FaultKind
from hil.faults.schedule import FaultSchedule, FaultWindow

KINDS: tuple[FaultKind, ...] = (
    FaultKind("controller.pause", "the controller process is stopped (SIGSTOP) for the window "
              "and continued (SIGCONT) after it: no replies, no heartbeats, no watchdog",
              exercises=("timing.missed_replies", "timing.heartbeat_period_max_s"),
              realtime_only=True),
    FaultKind("controller.kill", "the controller process is killed (SIGKILL) at the window's "
              "start: the valves keep their last command",
              exercises=("controller.failures", "timing.missed_replies")),
    FaultKind("controller.restart", "a reset mid-mission: the controller process is killed at "
              "the window's start and started again, fresh (no estimate, no setpoint until the "
              "next Setpoint frame)",
              exercises=("controller.failures", "timing.missed_replies"), realtime_only=True),
)

_PROCESS_BUSES = ("--bus slcan-pty, or udp_multicast:239.74.163.2 inside a private network "
                  "namespace")


def check_controller_faults(schedule: FaultSchedule, bus_spec: str | None,
                            controller: str) -> None:
    """Refuse, before the bus opens, a controller fault the run's controller cannot take."""
    for window in schedule.of("controller."):
        where = f"fault {window.spec()}"
        if controller == "external":
            raise ConfigError("the bench did not start an external controller and cannot "
                              "signal it; run the firmware stub (--controller kf or ma) as a "
                              f"process: {_PROCESS_BUSES}", source=where)
        if window.kind == "controller.restart" and bus_spec == "slcan-pty":
            raise ConfigError("with slcan-pty the stub is the adapter: a new process is a new "
                              "pseudo-terminal the bench's bus is not on; restart it on a bus "
                              "both outlive (udp_multicast:239.74.163.2 inside a private "
                              "network namespace, or socketcan:vcan0)", source=where)
        if bus_spec is None or bus_spec.startswith("virtual"):
            raise ConfigError("on the in-process virtual bus the firmware stub runs inside the "
                              "bench (in lock-step or on a thread), which cannot be paused, "
                              "killed or reset alone; run "
                              f"it as a process: {_PROCESS_BUSES}", source=where)


class ControllerFaults:
    """Plays the ``controller.*`` windows of ``schedule`` on ``controller`` (a
    :class:`~hil.runner.controller.StubProcess`), driven by :meth:`at`.

    Attributes:
        counts: what was done, by kind (report.json ``bus.faults``).
    """

    def __init__(self, controller, schedule: FaultSchedule):
        self.controller = controller
        self.windows: tuple[FaultWindow, ...] = schedule.of("controller.").windows
        self._started: set[int] = set()
        self._ended: set[int] = set()
        self._paused = False
        self.counts: dict[str, int] = {}
        self.restarts: list[threading.Thread] = []
        self._stop_process = controller.stop  # taken before the runner's stop is wrapped
        self._run_over = threading.Event()

    def at(self, t_s: float) -> None:
        """The run has reached ``t_s``: start and end the windows due."""
        for i, w in enumerate(self.windows):
            if i not in self._started and t_s >= w.start_s:
                self._started.add(i)
                self._begin(w)
            if (i in self._started and i not in self._ended and w.end_s is not None
                    and t_s >= w.end_s):
                self._ended.add(i)
                self._end(w)

    def _signal(self, sig: signal.Signals) -> bool:
        pid = getattr(self.controller, "pid", None)
        if pid is None or self.controller.gone() is not None:
            return False
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, sig)
            return True
        return False

    def _count(self, kind: str) -> None:
        self.counts[kind] = self.counts.get(kind, 0) + 1

    def _begin(self, w: FaultWindow) -> None:
        if w.kind == "controller.pause":
            if self._signal(signal.SIGSTOP):
                self._paused = True
                self._count(w.kind)
        elif w.kind == "controller.kill":
            if self._signal(signal.SIGKILL):
                self._count(w.kind)
        elif w.kind == "controller.restart" and self._signal(signal.SIGKILL):
            self._count(w.kind)
            # Started again off the loop's thread: a process takes a moment to come up, and the
            # loop keeps its schedule meanwhile (the missed replies are the reset's cost).
            thread = threading.Thread(target=self._start_again, daemon=True,
                                      name="controller-restart")
            thread.start()
            self.restarts.append(thread)

    def _start_again(self) -> None:
        controller = self.controller
        with contextlib.suppress(Exception):
            self._stop_process()
            controller.start()
        # The stub dies with the thread that started it (PR_SET_PDEATHSIG is per thread): this
        # one lives until the run is over.
        self._run_over.wait()

    def _end(self, w: FaultWindow) -> None:
        if w.kind == "controller.pause" and self._paused:
            self._signal(signal.SIGCONT)
            self._paused = False

    def close(self) -> None:
        """The run is over: a paused controller is continued (so that it can be stopped)."""
        if self._paused:
            self._signal(signal.SIGCONT)
            self._paused = False
        self._run_over.set()
        for thread in self.restarts:
            thread.join(timeout=25)
