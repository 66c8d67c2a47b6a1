"""The stub as an slcan USB-CAN adapter on a pseudo-terminal.

:class:`SlcanPtyBus` opens a pty and plays the *device* side of the Lawicel slcan ASCII protocol
on it, as a ``can.BusABC``: frames the host transmits (``tIIILDD..\\r``) come out of
:meth:`recv`, and frames given to :meth:`send` go to the host the way an adapter reports frames
it received from the CAN bus. A :class:`~firmware_stub.node.ControllerNode` runs over it
unchanged, and the host opens :attr:`device_path` with python-can's own slcan driver over pyserial
(``slcan:/dev/pts/N``, ``sleep_after_open=0``), exactly as it would a CANable or a USBtin.

What the device understands (one command per ``\\r``), and answers:

====================  ===============================================  ====================
command               meaning                                          answer
====================  ===============================================  ====================
``O`` / ``L``         open the channel (``L``: listen only)            ``\\r``
``C``                 close the channel; drops what the host had not   ``\\r``
                      read yet
``S0``-``S8``, ``s``  bit rate (accepted; the pty has no bit timing)   ``\\r``
(empty line)          python-can sends one for "no data bit rate"      ``\\r``
``tIIIL..``/``T..``   transmit a standard / extended frame             ``z\\r`` / ``Z\\r``
``rIIIL`` / ``R..``   transmit a remote frame                          ``z\\r`` / ``Z\\r``
``V``, ``N``, ``F``   version, serial number, status flags             ``V0101``, ``NVBS1``,
                                                                       ``F00``
``Z0``, ``M``, ``m``  timestamps off, acceptance code/mask (ignored)   ``\\r``
anything else         (CAN FD, ``Z1`` timestamps, malformed frames)    ``\\a`` (BELL)
====================  ===============================================  ====================

Transmit commands while the channel is closed get a BELL, and frames are reported to the host only
while it is open, as a real adapter does; python-can ignores the acknowledgements. Nothing here
blocks: if the host stops reading, frames for it are dropped once 4 KiB are waiting
(:attr:`dropped` counts them).
"""

from __future__ import annotations

import contextlib
import errno
import logging
import os
import select
import termios
import time
import tty
from collections import deque
from typing import Any

import can

log = logging.getLogger(__name__)

_OK = b"\r"
_BELL = b"\a"
_MAX_PENDING = 4096
_MAX_LINE = 64  # longer than any classic-CAN command; a runaway line is discarded


class SlcanPtyBus(can.BusABC):
    """A can.BusABC that is the device end of an slcan adapter on a fresh pseudo-terminal.

    Args:
        channel: ignored (the pty is created here); kept for ``can.Bus``-style construction.
        open_at_start: report frames to the host before it sends ``O`` (default False: as a
            real adapter, wait for the host to open the channel).
        **kwargs: passed to ``can.BusABC`` (``can_filters``).
    """

    def __init__(self, channel: Any = None, *, open_at_start: bool = False, **kwargs: Any):
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo, no CR->LF before the host's pyserial sets it so too
        os.set_blocking(self._master, False)
        self.device_path = os.ttyname(self._slave)
        self.channel_info = f"slcan device on {self.device_path}"
        self.is_open = open_at_start
        self.dropped = 0
        self.commands = 0
        self._rx = bytearray()
        self._tx = bytearray()
        self._frames: deque[can.Message] = deque()
        super().__init__(channel=self.device_path, **kwargs)

    # --- can.BusABC ----------------------------------------------------------------------

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        deadline = None if timeout is None else time.monotonic() + timeout
        while not self._frames:
            wait = None if deadline is None else max(0.0, deadline - time.monotonic())
            writers = [self._master] if self._tx else []
            try:
                readable, writable, _ = select.select([self._master], writers, [], wait)
            except (ValueError, OSError):  # the fd was closed by shutdown()
                return None, False
            if writable:
                self._flush()
            if readable:
                self._read()
            if not self._frames and deadline is not None and time.monotonic() >= deadline:
                return None, False
        return self._frames.popleft(), False

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Report a frame to the host (as if the adapter had received it from the bus)."""
        if not self.is_open:
            return  # a closed adapter reports nothing
        if msg.is_fd or msg.is_error_frame:
            raise can.CanOperationError("an slcan adapter reports classic CAN frames only")
        line = _format_frame(msg)
        if len(self._tx) + len(line) > _MAX_PENDING:
            self.dropped += 1
            return
        self._tx += line
        self._flush()

    def fileno(self) -> int:
        return self._master

    def shutdown(self) -> None:
        super().shutdown()
        for fd in (self._master, self._slave):
            if fd >= 0:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self._master = self._slave = -1  # select() on -1 fails at once, never on a reused fd

    # --- the device side of the protocol -------------------------------------------------

    def _read(self) -> None:
        try:
            chunk = os.read(self._master, 4096)
        except BlockingIOError:
            return
        except OSError as error:
            if error.errno == errno.EIO:  # no process has the slave open; we hold it, so rare
                return
            raise
        self._rx += chunk
        while True:
            end = self._rx.find(b"\r")
            if end < 0:
                if len(self._rx) > _MAX_LINE:
                    self._rx.clear()
                    self._reply(_BELL)
                return
            line = bytes(self._rx[:end]).strip(b"\n")
            del self._rx[: end + 1]
            self._command(line)

    def _command(self, line: bytes) -> None:
        self.commands += 1
        head = line[:1]
        if head in (b"t", b"T", b"r", b"R"):
            msg = _parse_frame(line)
            if msg is None or not self.is_open:
                self._reply(_BELL)
                return
            self._reply(b"z\r" if head in (b"t", b"r") else b"Z\r")
            self._frames.append(msg)
        elif line in (b"O", b"L"):
            self.is_open = True
            self._reply(_OK)
        elif line == b"C":
            self.is_open = False
            self._tx.clear()
            with contextlib.suppress(termios.error):
                termios.tcflush(self._slave, termios.TCIFLUSH)  # what the host had not read
            self._reply(_OK)
        elif line == b"" or line == b"Z0" or head in (b"S", b"s", b"M", b"m"):
            self._reply(_OK)
        elif line == b"V":
            self._reply(b"V0101\r")
        elif line == b"N":
            self._reply(b"NVBS1\r")
        elif line == b"F":
            self._reply(b"F00\r")
        else:
            self._reply(_BELL)

    def _reply(self, data: bytes) -> None:
        self._tx += data
        self._flush()

    def _flush(self) -> None:
        while self._tx:
            try:
                written = os.write(self._master, self._tx)
            except BlockingIOError:
                return
            except OSError as error:
                log.debug("slcan pty write failed: %r", error)
                self._tx.clear()
                return
            del self._tx[:written]


def _format_frame(msg: can.Message) -> bytes:
    if msg.is_extended_id:
        head = f"{'R' if msg.is_remote_frame else 'T'}{msg.arbitration_id:08X}{msg.dlc:d}"
    else:
        head = f"{'r' if msg.is_remote_frame else 't'}{msg.arbitration_id:03X}{msg.dlc:d}"
    data = "" if msg.is_remote_frame else bytes(msg.data).hex().upper()
    return (head + data).encode("ascii") + b"\r"


def _parse_frame(line: bytes) -> can.Message | None:
    """``tIIILDD..``, ``TIIIIIIIILDD..``, ``rIIIL``, ``RIIIIIIIIL``; None if malformed."""
    extended = line[:1] in (b"T", b"R")
    remote = line[:1] in (b"r", b"R")
    id_len = 8 if extended else 3
    try:
        text = line.decode("ascii")
        arbitration_id = int(text[1 : 1 + id_len], 16)
        dlc = int(text[1 + id_len], 16)
        body = text[2 + id_len :]
    except (UnicodeDecodeError, ValueError, IndexError):
        return None
    if dlc > 8 or arbitration_id > (0x1FFFFFFF if extended else 0x7FF):
        return None
    if remote:
        if body:
            return None
        data = None
    else:
        if len(body) != 2 * dlc:
            return None
        try:
            data = bytes.fromhex(body)
        except ValueError:
            return None
    return can.Message(
        timestamp=time.time(),
        arbitration_id=arbitration_id,
        is_extended_id=extended,
        is_remote_frame=remote,
        dlc=dlc,
        data=data,
    )
