"""Replay a recorded bus log onto a bus: every frame, in order, in real time or as fast as it goes.

Any format python-can reads (``can.LogReader``: .blf, .asc, .log, .csv, .trc, .mf4, .db) plays;
``can.MessageSync`` keeps the recorded spacing. Replaying only some frames (``frames=``) turns a
recorded run into a stimulus: play the bench's LoadCell and Setpoint frames at a real controller
and watch what it answers, as the paper played its logged load cell back through both filters.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import can

from hil.errors import ConfigError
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
    by_id: dict[int, int] = field(default_factory=dict)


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


def read_log(path: str | Path) -> can.io.generic.MessageReader:
    """``can.LogReader`` with errors a user can act on.

    Raises:
        ConfigError: the file is missing or python-can has no reader for its suffix.
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError("no such file", source=str(path))
    try:
        return can.LogReader(str(path))
    except (ValueError, NotImplementedError) as error:
        raise ConfigError(f"python-can cannot read this log: {error}", source=str(path)) from None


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
    first = last = None
    with read_log(path) as reader:
        selected = _select(reader, ids, error_frames, stats)
        messages = (can.MessageSync(selected, timestamps=True, skip=skip_s) if realtime
                    else can.MessageSync(selected, timestamps=False, gap=gap_s) if gap_s
                    else selected)
        try:
            for msg in messages:
                if stop is not None and stop.is_set():
                    stats.stopped = True
                    break
                first = msg.timestamp if first is None else first
                last = msg.timestamp
                try:
                    bus.send(msg)
                except can.CanError:
                    stats.failed += 1
                    continue
                stats.sent += 1
                stats.by_id[msg.arbitration_id] = stats.by_id.get(msg.arbitration_id, 0) + 1
        except KeyboardInterrupt:
            stats.stopped = True
    stats.wall_s = time.perf_counter() - start
    stats.recorded_s = (last - first) if first is not None else 0.0
    return stats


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
