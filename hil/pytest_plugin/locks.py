"""One test at a time on a shared interface: a lock per interface and channel.

Runs on the in-process virtual bus need no lock (each has its own channel), nor does
``slcan-pty`` (each run gets its own pseudo-terminal). Everything else (a real adapter, vcan,
a multicast group) is one medium that xdist workers, and other users of the same bench PC,
would otherwise talk into at once: the lock file ``/tmp/vbs-hil-<interface>-<channel>.lock``
serialises them across processes and users (the folder is the machine's ``/tmp``, not a
per-user ``$TMPDIR``). The lock is the operating system's (``flock``, ``LockFileEx`` on
Windows, through :func:`filelock.lock_descriptor`), so the kernel drops it when the holder exits
and a crashed worker never leaves a stale lock behind.

Because the folder is shared, the lock file may have been made, or planted, by someone else:

- it is opened without following a symbolic link and refused unless it is a regular file with
  one link (a planted link could otherwise make root's session overwrite a root-only file);
- a file this session's user does not own is never chmodded, truncated or written; it is only
  locked (a read-only descriptor locks as well);
- a lock held by another session names its holder (user, PID, since when) and is given up after
  ``--hil-lock-timeout`` seconds with that message, instead of waiting forever.
"""

from __future__ import annotations

import contextlib
import datetime
import errno
import math
import os
import re
import stat
import tempfile
import time
from pathlib import Path
from types import TracebackType

from filelock import lock_descriptor, unlock_descriptor

from hil.bus import SPECIAL_BUSES, parse_bus_spec

_UNSAFE = re.compile(r"[^A-Za-z0-9._-]+")
#: How long a session waits for an interface another session holds, by default: several
#: real-time runs of xdist siblings on one adapter, but not a forgotten session's whole day.
DEFAULT_TIMEOUT_S = 600.0
#: How often a waiting session tries again.
POLL_S = 0.05
#: A holder record is one short line; never read more of a file someone else may have made.
_RECORD_MAX_BYTES = 512
_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)
_NONBLOCK = getattr(os, "O_NONBLOCK", 0)  # a planted FIFO must not block the open


class LockError(Exception):
    """The interface's lock could not be taken: the message says why and what to do."""


def needs_lock(spec: str | None) -> bool:
    """True for a bus that other processes could be using at the same time."""
    if spec is None or spec in SPECIAL_BUSES:
        return False
    return parse_bus_spec(spec).interface != "virtual"


def lock_path(spec: str, directory: str | Path | None = None) -> Path:
    """The lock file of the interface and channel of ``spec`` (the bit rate does not count)."""
    parsed = parse_bus_spec(spec)
    name = f"vbs-hil-{parsed.interface}-{parsed.channel or 'default'}"
    if directory is None:
        directory = "/tmp" if os.path.isdir("/tmp") else tempfile.gettempdir()
    return Path(directory) / (_UNSAFE.sub("_", name).strip("_") + ".lock")


def _euid() -> int | None:
    geteuid = getattr(os, "geteuid", None)
    return geteuid() if geteuid is not None else None  # Windows: the temp folder is per user


def _user_name(uid: int | None) -> str:
    if uid is None:
        return os.environ.get("USERNAME", "?")
    try:
        import pwd

        return pwd.getpwuid(uid).pw_name
    except (ImportError, KeyError):
        return f"uid {uid}"


def open_lock_file(path: Path) -> tuple[int, bool]:
    """Open (or create) the lock file ``path`` safely: ``(descriptor, ours)``.

    ``ours`` is True when this process's user owns the file and opened it for writing, so it
    may record itself in it.
    Raises :class:`LockError` for a symbolic link, anything but a regular file, or a file with
    more than one hard link."""
    flags = _NOFOLLOW | _NONBLOCK | getattr(os, "O_BINARY", 0)
    writable = True
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | flags, 0o666)
    except PermissionError:
        writable = False
        # Another user's file (or fs.protected_regular refusing O_CREAT on it): a read-only
        # descriptor locks just as well.
        try:
            fd = os.open(path, os.O_RDONLY | flags)
        except OSError as error:
            raise _refusal(path, error) from None
    except OSError as error:
        raise _refusal(path, error) from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise LockError(f"lock file {path} is not a regular file ({_kind(info.st_mode)}): "
                            "refusing to use it; remove it if it is not yours")
        if info.st_nlink != 1:
            raise LockError(f"lock file {path} has {info.st_nlink} hard links: refusing to use "
                            "it (it may be a link to someone else's file); remove it")
    except BaseException:
        os.close(fd)
        raise
    euid = _euid()
    return fd, writable and (euid is None or info.st_uid == euid)


def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISDIR, "a folder"), (stat.S_ISFIFO, "a FIFO"),
                       (stat.S_ISSOCK, "a socket"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device")):
        if test(mode):
            return name
    return "not a file"


def _refusal(path: Path, error: OSError) -> LockError:
    if os.path.islink(path):
        try:
            target = f" to {os.readlink(path)}"
        except OSError:
            target = ""
        return LockError(f"lock file {path} is a symbolic link{target}: refusing to follow it "
                         "(someone may have planted it); remove it if it is not yours")
    if error.errno == errno.EISDIR or os.path.isdir(path):
        return LockError(f"lock file {path} is a folder: refusing to use it; remove it")
    return LockError(f"cannot open lock file {path}: {error.strerror or error}")


def holder_record() -> str:
    """The line a holder writes into its own lock file: who, which process, since when."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")
    since = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
    return (f"user={_user_name(_euid())} pid={os.getpid()} since={since}"
            + (f" worker={worker}" if worker else "") + "\n")


def _read_record(fd: int) -> dict[str, str]:
    try:
        os.lseek(fd, 0, os.SEEK_SET)
        text = os.read(fd, _RECORD_MAX_BYTES)
    except OSError:
        return {}
    fields = {}
    for word in text.decode("utf-8", "replace").split():
        key, sep, value = word.partition("=")
        if sep:
            fields[key] = value
    return fields


def _flock_holders(info: os.stat_result) -> list[int]:
    """PIDs that hold a lock on this file according to Linux's ``/proc/locks`` (else [])."""
    if not hasattr(os, "major"):  # Windows: no device numbers, no /proc
        return []
    wanted = f"{os.major(info.st_dev):02x}:{os.minor(info.st_dev):02x}:{info.st_ino}"
    pids = []
    with contextlib.suppress(OSError), open("/proc/locks", encoding="ascii",
                                             errors="replace") as locks:
        for line in locks:
            words = line.split()
            # "1: FLOCK  ADVISORY  WRITE 1234 08:01:5678 0 EOF" ("->" marks a waiter)
            if len(words) >= 6 and words[1] != "->" and words[5] == wanted:
                with contextlib.suppress(ValueError):
                    pids.append(int(words[4]))
    return pids


def _proc_user(pid: int) -> str | None:
    with contextlib.suppress(OSError, ValueError, IndexError):
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("Uid:"):
                return _user_name(int(line.split()[2]))  # the effective uid
    return None


def describe_holder(fd: int) -> str:
    """Who holds the lock on ``fd``'s file, as well as can be told: its record, checked
    against the kernel's list of lock holders where there is one (Linux)."""
    info = os.fstat(fd)
    record = _read_record(fd)
    pids = _flock_holders(info)
    if record.get("pid") and (not pids or record["pid"] in map(str, pids)):
        text = f"user {record.get('user', '?')}, PID {record['pid']}"
        if record.get("worker"):
            text += f" (xdist worker {record['worker']})"
        return text + f", since {record.get('since', '?')}" + ("" if pids else " (as recorded)")
    if pids:
        pid = pids[0]
        return (f"user {_proc_user(pid) or '?'}, PID {pid}, since an unknown time (no record "
                f"of its own in the lock file, which belongs to {_user_name(info.st_uid)})")
    return "a process that left no record (owner of the lock file: " \
        f"{_user_name(info.st_uid)})"


class InterfaceLock:
    """An exclusive lock on one interface for the length of a ``with`` block.

    Attributes:
        path: the lock file.
        timeout_s: how long to wait for another session's lock before :class:`LockError`.
        waited_s: how long the lock was held by someone else before this one got it.
    """

    def __init__(self, spec: str, directory: str | Path | None = None,
                 timeout_s: float = DEFAULT_TIMEOUT_S):
        self.spec = spec
        self.path = lock_path(spec, directory)
        self.timeout_s = timeout_s
        self.waited_s = 0.0
        self._fd: int | None = None

    def acquire(self) -> InterfaceLock:
        fd, ours = open_lock_file(self.path)
        start = time.monotonic()
        try:
            while not lock_descriptor(fd, blocking=False):
                waited = time.monotonic() - start
                if waited >= self.timeout_s:
                    raise LockError(
                        f"{self.spec}: the interface is in use by {describe_holder(fd)}; gave up "
                        f"after {waited:.1f} s (lock file {self.path}; wait longer with "
                        "--hil-lock-timeout SECONDS or ini hil_lock_timeout)")
                time.sleep(POLL_S)
            self.waited_s = time.monotonic() - start
            if ours:  # who holds it, for whoever wonders why they wait
                os.ftruncate(fd, 0)
                os.lseek(fd, 0, os.SEEK_SET)
                os.write(fd, holder_record().encode())
        except BaseException:
            os.close(fd)  # closing drops the lock too
            raise
        self._fd = fd
        return self

    def release(self) -> None:
        fd, self._fd = self._fd, None
        if fd is not None:
            with contextlib.suppress(OSError):
                unlock_descriptor(fd)
            os.close(fd)

    def __enter__(self) -> InterfaceLock:
        return self.acquire()

    def __exit__(
        self, kind: type[BaseException] | None, error: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.release()


def parse_timeout(text: str) -> float:
    """``--hil-lock-timeout`` / ``hil_lock_timeout``: seconds, 0 or more (0: do not wait)."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value) or value < 0:
        raise ValueError(f"got {text!r}; expected seconds to wait for a shared interface "
                         f"(a number, 0 or more; default {DEFAULT_TIMEOUT_S:g})")
    return value
