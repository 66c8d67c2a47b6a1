"""One test at a time on a shared interface: an ``fcntl.flock`` per interface and channel.

Runs on the in-process virtual bus need no lock (each has its own channel), nor does
``slcan-pty`` (each run gets its own pseudo-terminal). Everything else (a real adapter, vcan,
a multicast group) is one medium that xdist workers would otherwise talk into at once: the lock
file ``/tmp/vbs-hil-<interface>-<channel>.lock`` serialises them across processes (and users:
the folder is the machine's ``/tmp``, not a per-user ``$TMPDIR``). The kernel drops the lock when
the holder exits, so a crashed worker never leaves a stale lock behind. Where there is no
``fcntl`` (Windows) nothing is locked.
"""

from __future__ import annotations

import contextlib
import os
import re
import tempfile
import time
from pathlib import Path
from types import TracebackType

from hil.bus import parse_bus_spec
from hil.runner.controller import SLCAN_PTY

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX
    fcntl = None  # type: ignore[assignment]

_UNSAFE = re.compile(r"[^A-Za-z0-9._-]+")


def needs_lock(spec: str | None) -> bool:
    """True for a bus that other processes could be using at the same time."""
    if spec is None or spec in ("virtual", SLCAN_PTY):
        return False
    return parse_bus_spec(spec).interface != "virtual"


def lock_path(spec: str, directory: str | Path | None = None) -> Path:
    """The lock file of the interface and channel of ``spec`` (the bit rate does not count)."""
    parsed = parse_bus_spec(spec)
    name = f"vbs-hil-{parsed.interface}-{parsed.channel or 'default'}"
    if directory is None:
        directory = "/tmp" if os.path.isdir("/tmp") else tempfile.gettempdir()
    return Path(directory) / (_UNSAFE.sub("_", name).strip("_") + ".lock")


class InterfaceLock:
    """An exclusive lock on one interface for the length of a ``with`` block.

    Attributes:
        path: the lock file.
        waited_s: how long the lock was held by someone else before this one got it.
    """

    def __init__(self, spec: str, directory: str | Path | None = None):
        self.spec = spec
        self.path = lock_path(spec, directory)
        self.waited_s = 0.0
        self._fd: int | None = None

    def acquire(self) -> InterfaceLock:
        if fcntl is None:
            return self
        try:
            fd, writable = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o666), True
        except PermissionError:  # another user's lock file: a read-only descriptor locks too
            fd, writable = os.open(self.path, os.O_RDONLY), False
        start = time.perf_counter()
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            fcntl.flock(fd, fcntl.LOCK_EX)  # another test holds the interface: wait our turn
        self.waited_s = time.perf_counter() - start
        if writable:  # who holds it, for whoever wonders why they wait
            with contextlib.suppress(OSError):
                os.fchmod(fd, 0o666)  # the next user may lock it too, whatever our umask
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()} {os.environ.get('PYTEST_XDIST_WORKER', '')}\n".encode())
        self._fd = fd
        return self

    def release(self) -> None:
        fd, self._fd = self._fd, None
        if fd is not None and fcntl is not None:
            fcntl.flock(fd, fcntl.LOCK_UN)
            os.close(fd)

    def __enter__(self) -> InterfaceLock:
        return self.acquire()

    def __exit__(
        self, kind: type[BaseException] | None, error: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.release()
