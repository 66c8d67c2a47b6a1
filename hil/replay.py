"""Replay a recorded bus log onto a bus: every frame, in order, in real time or as fast as it goes.

Any format python-can reads (``can.LogReader``: .blf, .asc, .log, .csv, .trc, .mf4, .db) plays;
``can.MessageSync`` keeps the recorded spacing. Replaying only some frames (``frames=``) turns a
recorded run into a stimulus: play the bench's LoadCell and Setpoint frames at a real controller
and watch what it answers, as the paper played its logged load cell back through both filters.
"""

from __future__ import annotations

import contextlib
import math
import os
import struct
import threading
import time
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import can
import numpy as np

from hil.bus.health import ErrorStreak
from hil.errors import ConfigError
from hil.files import MAX_LOG_BYTES, check_regular_file
from hil.protocol import Codec, load_codec


@dataclass
class ReplayStats:
    """What a replay did."""

    sent: int = 0
    skipped: int = 0
    failed: int = 0
    wall_s: float = 0.0
    recorded_s: float = 0.0
    stopped: bool = False
    #: Why the replay ended early because the bus stayed broken (every send failing), or None.
    bus_broken: str | None = None
    by_id: dict[int, int] = field(default_factory=dict)
    #: Real time: the 99th percentile of how late a frame went out against its recorded
    #: spacing (the replayer's own schedule error, as the bench's self-check), or None.
    lateness_p99_us: float | None = None
    #: Real time: what the OS granted (SCHED_FIFO, affinity), one sentence each.
    scheduling: list[str] = field(default_factory=list)


def frame_ids(names: Iterable[str], codec: Codec | None = None) -> set[int]:
    """Arbitration IDs from DBC message names (``LoadCell``) or numbers (``0x100``, ``256``).

    Raises:
        ConfigError: for a name that is no message of the DBC and no number.
    """
    codec = codec or load_codec()
    by_name = {m.name.lower(): m.frame_id for m in codec.database.messages}
    out = set()
    for name in names:
        key = name.strip()
        if not key:
            continue
        if key.lower() in by_name:
            out.add(by_name[key.lower()])
            continue
        try:
            out.add(int(key, 0))
        except ValueError:
            raise ConfigError(
                f"got {key!r}; expected a message of the DBC "
                f"({', '.join(m.name for m in codec.database.messages)}) or an ID like 0x100",
                field="--frames") from None
    return out


#: What python-can's readers raise on a corrupt or truncated file (BLF: struct and zlib errors;
#: the text formats: ValueError, IndexError on a short line, UnicodeDecodeError).
LOG_READ_ERRORS = (OSError, ValueError, EOFError, IndexError, KeyError, TypeError,
                   NotImplementedError, struct.error, zlib.error, OverflowError)


def read_log(path: str | Path) -> can.io.generic.MessageReader:
    """``can.LogReader`` with errors a user can act on.

    Raises:
        ConfigError: the file is missing or no regular file (see :mod:`hil.files`), or
            python-can has no reader for its suffix.
    """
    path = check_regular_file(path, "a bus log python-can reads", max_bytes=MAX_LOG_BYTES)
    try:
        return can.LogReader(str(path))
    except ImportError as error:
        raise ConfigError(f"python-can needs {error.name or 'a package'} to read this log "
                          "(MF4: pip install 'vbs-hil[mf4]')", source=str(path)) from None
    except NotImplementedError:
        if path.suffix.lower() != ".mf4":
            raise
        # python-can's MF4Reader without asammdf; its own message names python-can's extra,
        # which would not reach this installation's hil.
        raise ConfigError("reading an MF4 log needs asammdf: pip install 'vbs-hil[mf4]'",
                          source=str(path)) from None
    except Exception as error:
        # asammdf's own MdfException (an empty or foreign .mf4) is no subclass of these.
        if not (isinstance(error, LOG_READ_ERRORS)
                or type(error).__module__.startswith("asammdf")):
            raise
        raise ConfigError(f"python-can cannot read this log: {_why(error)}",
                          source=str(path)) from None


#: How far back in time a frame of a bus log may be stamped. The bench stamps a ValveCmd with
#: the moment it took effect, which in fast mode is the modelled latency after its LoadCell
#: (``--latency-ms``, at most 1000 ms), and may come after later frames in the file.
MAX_BACKWARD_S = 1.0


def log_messages(path: str | Path, *, unclosed_ok: bool = False) -> Iterator[can.Message]:
    """Every frame of a bus log, checked as it is read.

    ``unclosed_ok``: a BLF whose writer never closed it (the recording process was killed) is
    read as far as it goes, for a run already known to be incomplete; otherwise it is refused.

    Raises:
        ConfigError: naming the file and the frame, for a file python-can cannot read (corrupt,
            truncated), a timestamp that is not finite, or one more than
            :data:`MAX_BACKWARD_S` before a frame already read.
    """
    source = str(path)
    latest = -math.inf
    index = 0
    with read_log(path) as reader:
        frames = iter(reader)
        while True:
            try:
                msg = next(frames)
            except StopIteration:
                _check_complete(reader, index, source, unclosed_ok=unclosed_ok)
                return
            except LOG_READ_ERRORS as error:
                raise ConfigError(f"python-can cannot read this log after frame {index}: "
                                  f"{_why(error)}", source=source) from None
            index += 1
            t = float(msg.timestamp)
            if not math.isfinite(t):
                raise ConfigError(f"frame {index}: timestamp {t!r}; expected a finite time",
                                  source=source)
            if t < latest - MAX_BACKWARD_S:
                raise ConfigError(
                    f"frame {index}: timestamp {t:.6f} s is {latest - t:.3f} s before a frame "
                    f"already read; expected frames in time order (within {MAX_BACKWARD_S:g} s)",
                    source=source)
            latest = max(latest, t)
            yield msg


def _check_complete(
    reader: can.io.generic.MessageReader, frames: int, source: str, *, unclosed_ok: bool = False
) -> None:
    """A BLF states its size and frame count in its header when its writer closes it; python-can
    stops quietly at a truncated container, so compare."""
    if not isinstance(reader, can.BLFReader):
        return
    size = os.stat(source).st_size  # the reader has closed its file at the end
    if reader.file_size <= _BLF_HEADER_SIZE and not reader.object_count and size > reader.file_size:
        if unclosed_ok:
            return
        raise ConfigError("was never closed by its writer (the recording process died?): its "
                          "header does not say how long it is; expected a complete BLF",
                          source=source)
    if reader.file_size != size or reader.object_count != frames:
        raise ConfigError(
            f"is truncated or corrupt: its header says {reader.file_size} bytes and "
            f"{reader.object_count} frames, the file has {size} bytes and {frames} readable "
            "frames; expected a complete BLF", source=source)


_BLF_HEADER_SIZE = 144


def count_frames(path: str | Path) -> int:
    """How many frames a bus log holds, reading it through :func:`log_messages`.

    Raises:
        ConfigError: as :func:`log_messages`, and for a log without a single frame.
    """
    n = sum(1 for _ in log_messages(path))
    if n == 0:
        raise ConfigError("holds no CAN frame; expected a bus log with frames", source=str(path))
    return n


def _why(error: BaseException) -> str:
    return f"{type(error).__name__}: {error}" if str(error) else type(error).__name__


def replay(
    path: str | Path,
    bus: can.BusABC,
    *,
    realtime: bool = True,
    ids: set[int] | None = None,
    error_frames: bool = False,
    skip_s: float = 60.0,
    gap_s: float = 0.0,
    stop: threading.Event | None = None,
) -> ReplayStats:
    """Send every frame of the log at ``path`` onto ``bus``.

    Args:
        realtime: keep the recorded spacing (``can.MessageSync``); else send back to back,
            ``gap_s`` apart.
        ids: send only frames with these arbitration IDs.
        error_frames: also send error frames (python-can's player skips them too).
        skip_s: realtime: shorten recorded silences longer than this.
        stop: set it to end the replay early.
    """
    stats = ReplayStats()
    start = time.perf_counter()
    errors = ErrorStreak()
    first = last = None
    lateness: list[float] = []
    reader = log_messages(path)
    try:
        selected = _select(reader, ids, error_frames, stats)
        messages = (_paced(selected, skip_s, lateness) if realtime
                    else can.MessageSync(selected, timestamps=False, gap=gap_s) if gap_s
                    else selected)
        with _realtime_scheduling(stats) if realtime else contextlib.nullcontext():
            try:
                for msg in messages:
                    if stop is not None and stop.is_set():
                        stats.stopped = True
                        break
                    first = msg.timestamp if first is None else first
                    last = msg.timestamp
                    try:
                        bus.send(msg)
                    except can.CanError as error:
                        # One frame the bus would not take is counted; a bus that refuses
                        # every frame for a while is gone, and the rest of the log is not
                        # played into it.
                        stats.failed += 1
                        if errors.error(time.perf_counter()):
                            stats.bus_broken = (f"the bus stayed broken: {errors.streak} frames "
                                                f"in a row could not be sent, the last: {error}")
                            break
                        continue
                    if errors.streak:
                        errors.ok()
                    stats.sent += 1
                    stats.by_id[msg.arbitration_id] = stats.by_id.get(msg.arbitration_id, 0) + 1
            except KeyboardInterrupt:
                stats.stopped = True
    finally:
        reader.close()
    stats.wall_s = time.perf_counter() - start
    stats.recorded_s = (last - first) if first is not None else 0.0
    if lateness:
        stats.lateness_p99_us = float(np.percentile(lateness, 99)) * 1e6
    return stats


@contextlib.contextmanager
def _realtime_scheduling(stats: ReplayStats) -> Iterator[None]:
    """The bench's own real-time measures for the replayer: SCHED_FIFO, no GC pauses. A
    replayer that keeps worse time than the bench would have a watcher judge its jitter; the
    short GIL switch keeps another thread of this process (a Notifier) from holding a deadline
    up for python's default 5 ms."""
    from hil.runner.realtime import (
        configure_realtime,
        gc_paused,
        restore_scheduling,
        short_gil_switch,
    )

    stats.scheduling = configure_realtime()
    try:
        with gc_paused(), short_gil_switch():
            yield
    finally:
        restore_scheduling()


def _paced(messages: Iterable[can.Message], skip_s: float,
           lateness: list[float]) -> Iterator[can.Message]:
    """Each frame at its recorded offset from the first, on absolute deadlines (sleep, then
    spin: :func:`hil.runner.realtime.sleep_until`), recorded silences longer than ``skip_s``
    shortened to it; how late each went out is appended to ``lateness``."""
    from hil.runner.realtime import sleep_until

    start_wall = None
    first_log = latest = 0.0
    skipped = 0.0
    for msg in messages:
        t = float(msg.timestamp)
        if start_wall is None:
            start_wall, first_log, latest = time.perf_counter(), t, t
        if t - latest > skip_s:
            skipped += t - latest - skip_s
        due = start_wall + (t - first_log - skipped)
        if t >= latest:  # a frame stamped before one already sent goes at once, unjudged
            lateness.append(max(sleep_until(due) - due, 0.0))
        latest = max(latest, t)
        yield msg


def _select(messages, ids, error_frames, stats):
    for msg in messages:
        if (msg.is_error_frame and not error_frames) or (
                ids is not None and msg.arbitration_id not in ids):
            stats.skipped += 1
            continue
        # The log's channel names where it was recorded (BLF: 0, 1, ...); a bus that routes by
        # channel (socketcan) would try to send it there, so it goes out on the bus given.
        msg.channel = None
        msg.is_rx = False
        yield msg
