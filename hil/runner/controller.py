"""The controller under test: where it runs and how the bench knows it is still there.

Where a stub controller runs is its *link* (``hil run --link``, :data:`LINKS`):

- ``lockstep`` (the default of a fast run with no ``--bus``): the firmware stub's logic stepped
  in the bench's own thread behind a :class:`~hil.bus.lockstep.LockstepBus`; every frame still
  goes through the codec as bytes, and the stub is built by the same ``ControllerNode``
  constructor as on a thread, with the same wall clock for its heartbeat and watchdog.
- ``thread``: the stub on a thread, on python-can's virtual bus (its real bus code).
- ``process``: the stub as a separate process on the bus ``--bus`` names.

In detail:

- ``ma`` / ``kf`` on the in-process virtual bus: the firmware stub on a thread, on its own bus
  object of the same virtual channel (so it is a separate node, as on a real bus).
- ``ma`` / ``kf`` on any other bus: the firmware stub as a separate process. With the bench spec
  ``slcan-pty`` the stub presents itself as an slcan USB-CAN adapter on a pseudo-terminal and the
  bench opens it with python-can's slcan driver, exactly as it would a CANable.
- ``external``: a controller already on the bus (a real ECU, anyone's controller).
"""

from __future__ import annotations

import collections
import contextlib
import os
import selectors
import subprocess
import sys
import threading
import time
from dataclasses import dataclass

import can

from firmware_stub.controllers import (
    DEFAULT_DT_S,
    DEFAULT_FILL_RATE_LBF_PER_S,
    DEFAULT_VENT_RATE_LBF_PER_S,
)
from hil.benchconfig import DEFAULT_STUB_START_TIMEOUT_S
from hil.bus import open_bus
from hil.bus.lockstep import LockstepBus
from hil.bus.open import SLCAN_PTY, opened_as
from hil.errors import ConfigError, ControllerError
from hil.protocol import Codec

#: The firmware stub's controllers (what a sweep, a study or a tune can run).
STUB_CONTROLLERS = ("ma", "kf")
#: What ``--controller`` names: a stub controller, or ``external`` (a board on the bus).
CONTROLLERS = (*STUB_CONTROLLERS, "external")
#: Where a stub controller runs: stepped in the bench's thread, on a thread, as a process.
LINKS = ("lockstep", "thread", "process")


def resolve_link(link: str | None, bus_spec: str | None, controller: str, fast: bool) -> str:
    """The link a run uses (:data:`LINKS`, or ``external``); ``None`` picks the default:
    ``lockstep`` for a fast run of a stub with no bus, else what the bus spec implies.

    Raises:
        ConfigError: a link the other options rule out, naming ``--link``.
    """
    if controller == "external":
        if link is not None:
            raise ConfigError(f"got {link!r}; an external controller is already on its bus, "
                              "the bench does not start it", field="--link")
        return "external"
    virtual = bus_spec is None or bus_spec.startswith("virtual")
    if link is None:
        if bus_spec is None:
            return "lockstep" if fast else "thread"
        return "thread" if virtual else "process"
    if link not in LINKS:
        raise ConfigError(f"got {link!r}; expected one of {', '.join(LINKS)}", field="--link")
    if link == "lockstep" and (bus_spec is not None or not fast):
        raise ConfigError(
            "lockstep steps the stub inside the bench, in simulated time: it takes --fast and "
            f"no --bus (got {'--bus ' + bus_spec if bus_spec else '--realtime'})", field="--link")
    if link == "thread" and not virtual:
        raise ConfigError(f"a stub on a thread is on the in-process virtual bus; got --bus "
                          f"{bus_spec} (use --link process, or no --link)", field="--link")
    if link == "process" and virtual:
        raise ConfigError("a stub process needs a bus other processes can reach: --bus "
                          "slcan-pty, udp_multicast:GROUP or socketcan:IFACE", field="--link")
    return link


@dataclass(frozen=True)
class StubSettings:
    """What the stub is started with (the Kalman model rates are the controller's belief)."""

    controller: str
    deadband_lbf: float
    kf_fill_rate_lbf_per_s: float = DEFAULT_FILL_RATE_LBF_PER_S
    kf_vent_rate_lbf_per_s: float = DEFAULT_VENT_RATE_LBF_PER_S
    sample_period_s: float = DEFAULT_DT_S  # the load cell's, from the plant profile
    #: the DBC and mapping a stub process is started with (None: the repository's)
    dbc: str | None = None
    mapping: str | None = None

    def argv(self) -> list[str]:
        protocol = [*(["--dbc", self.dbc] if self.dbc else []),
                    *(["--mapping", self.mapping] if self.mapping else [])]
        return [*protocol,
            "--controller", self.controller,
            "--deadband", f"{self.deadband_lbf:g}",
            "--kf-fill-rate", f"{self.kf_fill_rate_lbf_per_s:g}",
            "--kf-vent-rate", f"{self.kf_vent_rate_lbf_per_s:g}",
            "--sample-period", repr(self.sample_period_s),
        ]


class ControllerUnderTest:
    """Base: an external controller the bench neither starts nor stops."""

    description = "external controller on the bus"

    def start(self) -> None:
        """Bring the controller up (nothing to do for an external one)."""

    def stop(self) -> None:
        """Take it down again; safe to call twice."""

    def gone(self) -> str | None:
        """Why the controller is no longer there, or None while it may be."""
        return None


def _stub_node(bus: can.BusABC, settings: StubSettings, codec: Codec, **how):
    """The firmware stub's node on ``bus``, the same for a thread and for lock-step (``how``:
    how it is served, its poll or its clock)."""
    from firmware_stub.node import ControllerNode

    return ControllerNode(
        bus,
        controller=settings.controller,
        deadband_lbf=settings.deadband_lbf,
        kf_fill_rate_lbf_per_s=settings.kf_fill_rate_lbf_per_s,
        kf_vent_rate_lbf_per_s=settings.kf_vent_rate_lbf_per_s,
        codec=codec,
        sample_period_s=settings.sample_period_s,
        **how,
    )


class StubThread(ControllerUnderTest):
    """The firmware stub on a thread, on its own bus object of the same virtual channel."""

    def __init__(self, channel: str, settings: StubSettings, codec: Codec):
        self.description = f"firmware stub '{settings.controller}' on a thread"
        self._bus = can.Bus(interface="virtual", channel=channel)
        # A sweep stops hundreds of these: a 50 ms poll each was a tenth of a run.
        self._node = _stub_node(self._bus, settings, codec, poll_s=0.005)

    def start(self) -> None:
        self._node.start()

    def stop(self) -> None:
        self._node.stop()
        self._bus.shutdown()

    def gone(self) -> str | None:
        if not self._node.is_running():
            error = self._node.error
            return f"stub thread stopped ({error})" if error else "stub thread stopped"
        return None


class StubLockstep(ControllerUnderTest):
    """The firmware stub stepped in the bench's thread: the frames the bench sends on
    :attr:`bus` go to the stub's logic at once, and its answers wait for the bench's next recv.

    The node is built by the same :class:`~firmware_stub.node.ControllerNode` constructor as on
    a thread (estimator, Kalman rates, heartbeat count, the wall clock at start); only the loop
    that would serve it on a thread is the bus's stepping instead.
    """

    def __init__(self, settings: StubSettings, codec: Codec, channel: str = "lockstep"):
        self.description = f"firmware stub '{settings.controller}' in lock-step (no thread)"
        self.bus = LockstepBus(channel)
        node = _stub_node(self.bus, settings, codec, clock=self.bus.clock)
        self.bus.connect(node.logic)

    def stop(self) -> None:
        self.bus.shutdown()

    def gone(self) -> str | None:
        error = self.bus.node_error
        return f"stub stopped ({error})" if error else None


class StubProcess(ControllerUnderTest):
    """The firmware stub as a separate process (``python -m firmware_stub``).

    Args:
        bus_spec: the bus for the stub, or None with ``slcan_pty`` to make it an slcan adapter.
        settings: controller and deadband.
        slcan_pty: start it with ``--slcan-pty``; :attr:`device` is then its pty path.
    """

    def __init__(self, bus_spec: str | None, settings: StubSettings, *, slcan_pty: bool = False):
        self.bus_spec = bus_spec
        self.settings = settings
        self.slcan_pty = slcan_pty
        self.device: str | None = None
        self.description = (
            f"firmware stub '{settings.controller}' as a process on "
            + ("an slcan pseudo-terminal" if slcan_pty else str(bus_spec))
        )
        self._process: subprocess.Popen | None = None

    def start(self, timeout_s: float = DEFAULT_STUB_START_TIMEOUT_S) -> None:
        argv = [sys.executable, "-m", "firmware_stub", *self.settings.argv()]
        argv += ["--slcan-pty"] if self.slcan_pty else ["--bus", str(self.bus_spec)]
        # The stub dies with the bench, however the bench dies (a SIGKILL included): the
        # kernel kills it when this process is gone (Linux), and it stops when the pipe on its
        # stdin, whose only writer is this process, closes. An orphaned stub would answer the
        # next run's frames and make a run with no controller of its own pass.
        argv += ["--parent", str(os.getpid())]
        self._process = subprocess.Popen(
            argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.PIPE,
        )
        # Read the raw pipe with our own line buffer: the device line and the ready line may
        # come in one read, and a buffered readline() would then leave the selector asleep.
        fd = self._process.stdout.fileno()
        deadline = time.monotonic() + timeout_s
        selector = selectors.DefaultSelector()
        selector.register(fd, selectors.EVENT_READ)
        pending = b""
        try:
            while time.monotonic() < deadline:
                if not selector.select(timeout=max(deadline - time.monotonic(), 0.0)):
                    break
                chunk = os.read(fd, 4096)
                if not chunk:
                    break
                pending += chunk
                *lines, pending = pending.split(b"\n")
                for raw in lines:
                    line = raw.decode(errors="replace")
                    if line.startswith("slcan device:"):
                        self.device = line.split(":", 1)[1].strip()
                    if line.startswith("firmware-stub ready"):
                        self._drain()
                        return
        finally:
            selector.close()
        self.stop(close_pipes=False)
        stderr = self._process.stderr.read().decode(errors="replace").strip()
        self.stop()
        raise ControllerError(
            f"the firmware stub did not come up within {timeout_s:g} s "
            f"({' '.join(argv[1:])}): {stderr or 'no message'}; a slow or loaded machine may "
            "need longer: --stub-timeout S, or stub_start_timeout_s in vbs-hil.toml"
        )

    def _drain(self) -> None:
        """Keep reading the stub's stdout and stderr: a full pipe would block it mid-run.
        The last lines of stderr are kept for the report of a stub that dies."""
        self.stderr_tail: collections.deque[str] = collections.deque(maxlen=20)
        for stream, keep in ((self._process.stdout, False), (self._process.stderr, True)):
            threading.Thread(target=self._read_all, args=(stream, keep), daemon=True).start()

    def _read_all(self, stream, keep: bool) -> None:
        with contextlib.suppress(OSError, ValueError):
            for raw in iter(stream.readline, b""):
                if keep:
                    self.stderr_tail.append(raw.decode(errors="replace").rstrip())

    def stop(self, *, close_pipes: bool = True) -> None:
        process = self._process
        if process is None:
            return
        if process.poll() is None:
            process.terminate()
            try:
                process.wait(timeout=5)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait(timeout=5)
        if not close_pipes:
            return
        for stream in (process.stdin, process.stdout, process.stderr):
            with contextlib.suppress(OSError, ValueError):
                stream.close()

    def gone(self) -> str | None:
        process = self._process
        if process is None or process.poll() is None:
            return None
        code = process.returncode
        if code < 0:
            with contextlib.suppress(ValueError):
                import signal

                return f"process was killed by {signal.Signals(-code).name}"
            return f"process was killed by signal {-code}"
        return f"process exited with code {code}"

    @property
    def pid(self) -> int | None:
        return self._process.pid if self._process else None


def virtual_channel() -> str:
    """A virtual channel no other run in this process or machine shares."""
    virtual_channel.count += 1  # type: ignore[attr-defined]
    return f"hil-{os.getpid()}-{virtual_channel.count}"  # type: ignore[attr-defined]


virtual_channel.count = 0  # type: ignore[attr-defined]


def open_bench_bus(
    bus_spec: str | None, controller: str, settings: StubSettings, codec: Codec,
    link: str | None = None, *,
    bus_kwargs: dict | None = None, stub_start_timeout_s: float = DEFAULT_STUB_START_TIMEOUT_S,
) -> tuple[can.BusABC, ControllerUnderTest, str]:
    """Open the bench's bus and put the controller on it; return (bus, controller, spec used).

    With no spec and a stub controller, the in-process virtual bus is used, unless ``link`` is
    ``lockstep`` (:func:`resolve_link` gives the default). ``bus_kwargs`` (bit rates, FD, a
    driver's own keywords) go to ``can.Bus`` for the bench's end; the stub process opens its
    own end from the spec alone.
    """
    bus_kwargs = dict(bus_kwargs or {})
    if controller not in CONTROLLERS:
        raise ControllerError(f"--controller must be one of {', '.join(CONTROLLERS)}, "
                              f"got {controller!r}")
    if link == "lockstep":
        # Named like a virtual channel, so that a report tells one run's link from another's.
        channel = virtual_channel()
        lockstep = StubLockstep(settings, codec, channel)
        return lockstep.bus, lockstep, f"lockstep:{channel}"
    if controller == "external":
        if bus_spec == SLCAN_PTY:
            raise ControllerError("slcan-pty starts the firmware stub; an external controller "
                                  "needs the bus it is on, e.g. --bus slcan:/dev/ttyACM0")
        bus = open_bus(bus_spec, **bus_kwargs)
        return bus, ControllerUnderTest(), bus_spec or _label(opened_as(bus))
    if bus_spec is None or bus_spec.startswith("virtual"):
        channel = bus_spec.partition(":")[2] if bus_spec else ""
        channel = channel or virtual_channel()
        bus = can.Bus(interface="virtual", channel=channel)
        stub: ControllerUnderTest = StubThread(channel, settings, codec)
        stub.start()
        return bus, stub, f"virtual:{channel}"
    if bus_spec == SLCAN_PTY:
        process = StubProcess(None, settings, slcan_pty=True)
        process.start(stub_start_timeout_s)
        if process.device is None:
            process.stop()
            raise ControllerError("the firmware stub did not print its slcan device path")
        try:
            bus = open_bus(f"slcan:{process.device}", **bus_kwargs)
            return bus, process, f"slcan:{process.device}"
        except Exception:
            process.stop()
            raise
    bus = open_bus(bus_spec, **bus_kwargs)
    process = StubProcess(bus_spec, settings)
    try:
        process.start(stub_start_timeout_s)
    except Exception:
        bus.shutdown()
        raise
    return bus, process, bus_spec


def _label(opened: dict) -> str:
    """``interface:channel`` of a bus opened from python-can's own configuration."""
    interface, channel = opened.get("interface"), opened.get("channel")
    return f"{interface}:{channel}" if channel is not None else str(interface)
