"""The one way the bench reads a file a user named: scenarios, plant profiles, DBCs, bus logs,
traces and reports.

A path a user gives may be a folder, a FIFO (which blocks a reader forever), a device
(``/dev/zero`` reads until memory runs out), a symlink loop, unreadable or not text. Each is
refused here, from ``os.stat`` before anything is opened, with a :class:`~hil.errors.ConfigError`
that names the file and says what was expected; what is read is capped in bytes.
"""

from __future__ import annotations

import errno
import os
import stat
from pathlib import Path

from hil.errors import ConfigError

#: Caps on what is read, by kind of file. Generous: a shipped scenario is 1 kB, a plant profile
#: 2 kB, the DBC 4 kB, a 315 s run's trace 0.5 MB and its BLF 0.1 MB.
MAX_TEXT_BYTES = 16 * 1024 * 1024
MAX_LOG_BYTES = 2 * 1024 * 1024 * 1024

_KINDS = (
    (stat.S_ISDIR, "a folder"),
    (stat.S_ISFIFO, "a FIFO (named pipe)"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
)


def _size_text(n: int) -> str:
    return f"{n / 2**20:g} MiB" if n < 2**30 else f"{n / 2**30:g} GiB"


def check_regular_file(path: str | Path, what: str, *, max_bytes: int = MAX_TEXT_BYTES) -> Path:
    """``path`` if it is a regular file of at most ``max_bytes``, for a reader that opens it
    itself (python-can's log readers, cantools).

    Args:
        what: what the file should be, for the message (``a scenario (.toml)``).

    Raises:
        ConfigError: naming the file: missing, a symlink loop, a folder, FIFO, device or socket,
            too large, or not readable.
    """
    path = Path(path)
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise ConfigError(f"no such file; expected {what}", source=str(path)) from None
    except OSError as error:
        why = ("a symlink loop" if error.errno == errno.ELOOP
               else error.strerror or type(error).__name__)
        raise ConfigError(f"cannot be read ({why}); expected {what}", source=str(path)) from None
    for test, kind in _KINDS:
        if test(st.st_mode):
            raise ConfigError(f"is {kind}; expected {what}, a regular file", source=str(path))
    if st.st_size > max_bytes:
        raise ConfigError(f"is {_size_text(st.st_size)}; expected {what} of at most "
                          f"{_size_text(max_bytes)}", source=str(path))
    if not os.access(path, os.R_OK):
        raise ConfigError(f"cannot be read (permission denied); expected {what}",
                          source=str(path))
    return path


def read_bytes(path: str | Path, what: str, *, max_bytes: int = MAX_TEXT_BYTES) -> bytes:
    """The bytes of a regular file, at most ``max_bytes`` (see :func:`check_regular_file`).

    The file is opened with ``O_NONBLOCK`` and checked again through its descriptor, so a path
    swapped for a FIFO between the check and the open cannot block the read.
    """
    path = check_regular_file(path, what, max_bytes=max_bytes)
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    except OSError as error:
        raise ConfigError(f"cannot be read ({error.strerror}); expected {what}",
                          source=str(path)) from None
    with os.fdopen(fd, "rb") as handle:
        try:
            info = os.fstat(fd)
            if not stat.S_ISREG(info.st_mode):
                raise ConfigError(f"is no longer a regular file; expected {what}",
                                  source=str(path))
            # Sized by the file, not the cap: read(n) allocates n bytes first (16 MB a run
            # for three small TOML files); one that grew meanwhile is read on to the cap.
            data = handle.read(min(info.st_size, max_bytes) + 1)
            if len(data) > info.st_size:
                data += handle.read(max_bytes + 1 - len(data))
        except OSError as error:
            raise ConfigError(f"cannot be read ({error.strerror}); expected {what}",
                              source=str(path)) from None
    if len(data) > max_bytes:
        raise ConfigError(f"is larger than {_size_text(max_bytes)}; expected {what}",
                          source=str(path))
    return data


def read_text(path: str | Path, what: str, *, max_bytes: int = MAX_TEXT_BYTES) -> str:
    """The UTF-8 text of a regular file (see :func:`read_bytes`).

    Raises:
        ConfigError: as :func:`read_bytes`, or naming the first byte that is not UTF-8.
    """
    data = read_bytes(path, what, max_bytes=max_bytes)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as error:
        line = data[: error.start].count(b"\n") + 1
        raise ConfigError(f"line {line}: byte 0x{data[error.start]:02x} is not UTF-8 text; "
                          f"expected {what}", source=str(path)) from None


#: Suffixes python-can writes and reads that a run still does not record into, and why.
#: MF4: python-can's writer (asammdf) keeps every frame in memory and writes the file only when
#: it closes, so a killed run would leave an empty file and a long one grows without bound.
#: Reading one (hil check, hil replay) works with the mf4 extra.
_NOT_RECORDED = {".mf4": "python-can's MF4 writer holds the whole log in memory until the run "
                 "ends, so a killed run would leave an empty file"}


def check_bus_log_name(name: str) -> str:
    """``name`` if it is a bus log file name a run can write into its folder.

    Raises:
        ConfigError: (field ``--bus-log``) for a path (it would be written outside the run
            folder), a suffix python-can has no writer for or cannot read back (``.txt``), or
            ``.mf4`` (see :data:`_NOT_RECORDED`).
    """
    import can

    if not name or Path(name).name != name or name in (".", ".."):
        raise ConfigError(f"got {name!r}; expected a file name (no folder) such as bus.blf: "
                          "the log is written into the run's folder", field="--bus-log")
    path = Path(name)
    compressed = name.lower().endswith(".gz")
    suffix = (path.with_suffix("").suffix if compressed else path.suffix).lower()
    # Only what python-can can also read back: a log that `hil check` cannot judge is no record
    # (.txt is python-can's Printer, text for people).
    readable = set(can.io.logger.MESSAGE_WRITERS) & set(can.io.player.MESSAGE_READERS)
    writers = sorted(readable - set(_NOT_RECORDED))
    if suffix not in readable:
        why = (f"python-can writes {suffix} but cannot read it back, so hil check could not "
               "judge it" if suffix in can.io.logger.MESSAGE_WRITERS else
               f"python-can has no writer for {suffix or 'a name without a suffix'!r}")
        raise ConfigError(f"got {name!r}: {why}; use one of {', '.join(writers)}",
                          field="--bus-log")
    if suffix in _NOT_RECORDED:
        raise ConfigError(f"got {name!r}: {_NOT_RECORDED[suffix]}; use one of "
                          f"{', '.join(writers)} (a BLF converts to MF4 afterwards, in CANape "
                          "or asammdf)",
                          field="--bus-log")
    return name


def writable_file(path: str | Path, field: str) -> Path:
    """``path`` if a file can be written there: its folder exists or can be made, and the path
    is no folder, FIFO or device. Checked before any work, so a bad output path costs nothing.

    Raises:
        ConfigError: naming the option and the path.
    """
    path = Path(path)
    folder = path.parent
    for parent in (folder, *folder.parents):
        if parent.exists():
            if not parent.is_dir():
                raise ConfigError(f"{parent} is not a folder; expected a path whose folders "
                                  "exist or can be made", source=str(path), field=field)
            if not os.access(parent, os.W_OK | os.X_OK):
                raise ConfigError(f"cannot write in {parent} (permission denied)",
                                  source=str(path), field=field)
            break
    if path.exists() and not path.is_file():
        raise ConfigError("exists and is not a regular file; expected a file to write",
                          source=str(path), field=field)
    return path
