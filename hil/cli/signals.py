"""SIGTERM and SIGHUP stop a subcommand as Ctrl-C does: ``hil run``, ``hil sweep``, ``hil tune``.

A stopped command keeps what it recorded and exits with the shell's code for the signal
(``128 + signal``: 143 for SIGTERM, 129 for SIGHUP).
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator

#: The signals that stop a command like Ctrl-C does (SIGHUP where the platform has it).
STOP_SIGNALS = tuple(getattr(signal, name) for name in ("SIGTERM", "SIGHUP")
                     if hasattr(signal, name))


@contextlib.contextmanager
def stop_on_signals(stop: threading.Event | None = None) -> Iterator[list[int]]:
    """While inside, :data:`STOP_SIGNALS` stop the command; yields the list each signal's number
    is appended to (exit with ``128 + received[0]``). The old handlers are back on leaving.

    With ``stop`` (``hil run``), a signal sets it: the loop ends at its next sample, as after
    ``q``, and closes its files. Without (``hil sweep``, ``hil tune``), the first signal raises
    KeyboardInterrupt in the main thread, once: a study's Ctrl-C path (queued cases cancelled,
    running ones stopped, what finished kept); later ones are only recorded. Those two nest
    that inside one with an Event nobody waits on (a signal only recorded), so that from the
    study's end, with no gap, a signal cannot cut the printing and writing of what it found;
    they exit with its code afterwards. Outside the main thread Python cannot take signals:
    nothing is installed and the list stays empty.
    """
    received: list[int] = []

    def handler(signum: int, _frame: object) -> None:
        received.append(signum)
        if stop is not None:
            stop.set()
        elif len(received) == 1:
            raise KeyboardInterrupt

    previous = {}
    if threading.current_thread() is threading.main_thread():
        previous = {sig: signal.signal(sig, handler) for sig in STOP_SIGNALS}
    try:
        yield received
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)
