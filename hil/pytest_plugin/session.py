"""The plugin's state for one pytest session, kept in ``config.stash[HIL_SESSION]``.

It holds the resolved options, answers which bench features this session has (for the markers,
probed lazily and once), picks each run's bus and controller, holds the interface locks and
keeps the gap an external controller's watchdog needs between runs.
"""

from __future__ import annotations

import contextlib
import errno
import itertools
import os
import re
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import can
import pytest

from hil.bus import parse_bus_spec
from hil.pytest_plugin.locks import InterfaceLock, LockError, lock_path, needs_lock
from hil.pytest_plugin.options import HilOptions
from hil.runner.controller import SLCAN_PTY

#: Markers that name a feature of the bench; a test carrying one is skipped without it.
FEATURES = {
    "hil": "needs a bench: the plugin's simulated one, or a bus with a controller on it",
    "realtime": "needs the real-time clock (--hil-realtime)",
    "vcan": "needs SocketCAN vcan0 (runs in the guest-kernel CI stage)",
    "hardware": "needs a real CAN adapter: detected, or named by --hil-bus",
    "stub": "characterises the firmware stub's own controllers (ma/kf): skipped with "
    "--hil-controller external; in such a test the controller= argument always wins",
}
#: A test using one of these fixtures needs a bench: it gets the ``hil`` marker.
HIL_FIXTURES = frozenset({"hil_run", "hil_bus", "hil_link", "hil_measure"})
#: USB VID:PID of slcan adapters worth naming when detected (CANable).
SLCAN_USB_IDS = frozenset({(0x16D0, 0x117E)})
#: Bus silence before a run against an external controller: longer than its watchdog (0.5 s,
#: fixtures/vbs.dbc), after which it accepts any LoadCell counter again.
QUIET_S = 0.6
_UNSAFE = re.compile(r"[^A-Za-z0-9._\[\]=+,-]+")


def safe_component(text: str, limit: int = 120) -> str:
    """``text`` as one file name inside its folder: no separators, never ``.`` or ``..``.

    Scenario names and test ids come from files the user wrote (``name = "../../x"``); a run's
    folder must stay under ``--hil-out`` whatever they say."""
    safe = _UNSAFE.sub("_", text)[:limit]
    return safe if safe.strip(".") else safe.replace(".", "_") or "_"


def is_virtual(spec: str | None) -> bool:
    return spec is None or spec == "virtual" or spec.startswith("virtual:")


def is_adapter(spec: str | None) -> bool:
    """True if ``spec`` names a real adapter (not the virtual bus, vcan, multicast or the pty)."""
    if is_virtual(spec) or spec == SLCAN_PTY:
        return False
    parsed = parse_bus_spec(spec)
    if parsed.interface == "udp_multicast":
        return False
    return not (parsed.interface == "socketcan" and (parsed.channel or "").startswith("vcan"))


def detect_adapters() -> list[str]:
    """Real adapters on this machine: physical SocketCAN interfaces and CANable slcan ports."""
    found = []
    net = Path("/sys/class/net")
    if net.is_dir():
        for dev in sorted(net.iterdir()):
            try:
                is_can = (dev / "type").read_text().strip() == "280"  # ARPHRD_CAN
            except OSError:
                continue
            if is_can and (dev / "device").exists():  # vcan and vxcan have no device
                found.append(f"socketcan:{dev.name}")
    try:
        from serial.tools import list_ports

        found += [f"slcan:{p.device}" for p in list_ports.comports()
                  if (p.vid, p.pid) in SLCAN_USB_IDS]
    except ImportError:
        pass
    return found


def probe_socketcan(channel: str) -> str | None:
    """None if a SocketCAN bus opens on ``channel``, else why not."""
    try:
        bus = can.Bus(interface="socketcan", channel=channel)
    except OSError as error:
        why = {errno.EAFNOSUPPORT: "this kernel has no AF_CAN",
               errno.ENODEV: f"no interface {channel}"}.get(error.errno, str(error))
        return f"no SocketCAN {channel} here ({why})"
    except Exception as error:  # python-can may wrap it
        return f"no SocketCAN {channel} here ({error})"
    bus.shutdown()
    return None


def python_can_configured() -> str | None:
    """The interface:channel python-can's own configuration names, or None."""
    try:
        config = can.util.load_config()
    except Exception:
        return None
    interface = config.get("interface")
    if not interface:
        return None
    channel = config.get("channel")
    return f"{interface}:{channel}" if channel else str(interface)


@dataclass
class FailedTest:
    """The checks of one failed test, for the terminal summary (rebuilt from its properties)."""

    nodeid: str
    runs: list[dict] = field(default_factory=list)
    checks: list[tuple[str, dict]] = field(default_factory=list)


class HilSession:
    """The plugin's state for one session."""

    def __init__(self, config: pytest.Config, options: HilOptions):
        self.config = config
        self.options = options
        self.failed: list[FailedTest] = []
        self._probes: dict[str, str | None] = {}
        self._detected: list[str] | None = None
        self._channels = itertools.count(1)
        self.worker = os.environ.get("PYTEST_XDIST_WORKER", "")
        self._quiet_from = 0.0
        self._held: dict[Path, list] = {}  # lock file -> [InterfaceLock, holders]

    @contextlib.contextmanager
    def interface_lock(self, spec: str | None, controller: str) -> Iterator[None]:
        """Hold the lock of the interface of ``spec`` (none needed: do nothing). Re-entrant
        within the process: a test that opens the same interface twice does not wait for
        itself."""
        target = self.lock_spec(spec, controller)
        if target is None:
            yield
            return
        path = lock_path(target)
        held = self._held.get(path)
        if held is None:
            lock = InterfaceLock(target, timeout_s=self.options.lock_timeout_s)
            try:
                lock.acquire()
            except LockError as error:
                refused = str(error)
            else:
                refused = None
            if refused is not None:  # outside the except: one line, no chained traceback
                pytest.fail(refused, pytrace=False)
            held = self._held[path] = [lock, 0]
        held[1] += 1
        try:
            yield
        finally:
            held[1] -= 1
            if held[1] == 0:
                del self._held[path]
                held[0].release()

    # -- the session's bus, tried once ---------------------------------------------------

    def bus_kwargs_for(self, spec: str | None) -> dict:
        """The bench config's ``can.Bus`` keywords for a run on ``spec``: the session's own bus
        only (a fresh virtual channel, or a detected adapter, takes none)."""
        return dict(self.options.bus_kwargs) if spec is not None and spec == self.options.bus \
            else {}

    def check_bus(self) -> str | None:
        """Why the session's bus cannot be opened, or None: tried once, before the first test,
        so that a missing adapter is one session error and not the same traceback per test.

        Nothing to try for the in-process virtual bus or ``slcan-pty`` (the stub makes it); a
        bus another session holds the lock of is in use there, so it exists.
        """
        spec = self.options.bus
        external_default = spec is None and self.options.external
        if not external_default and (is_virtual(spec) or spec == SLCAN_PTY):
            return None
        from hil.bus import open_bus
        from hil.errors import HilError

        target = self.lock_spec(spec, self.options.controller or "")
        lock = InterfaceLock(target, timeout_s=0.0) if target is not None else None
        if lock is not None:
            try:
                lock.acquire()
            except LockError:
                return None
        try:
            bus = open_bus(spec, **self.bus_kwargs_for(spec))
        except HilError as error:
            return str(error)
        finally:
            if lock is not None:
                lock.release()
        with contextlib.suppress(Exception):
            bus.shutdown()
        return None

    # -- an external controller between runs ----------------------------------------------

    def before_external(self, item: pytest.Item, bus: str | None) -> None:
        """Let the board's watchdog resynchronise it, then let the bench's conftest reset it."""
        wait = self._quiet_from - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        item.config.hook.pytest_hil_prepare_controller(item=item, bus=bus)

    def after_external(self) -> None:
        self._quiet_from = time.monotonic() + QUIET_S

    # -- features ------------------------------------------------------------------------

    def missing(self, feature: str) -> str | None:
        """Why this session lacks ``feature`` (the skip reason), or None if it has it."""
        if feature not in self._probes:
            self._probes[feature] = getattr(self, f"_probe_{feature}")()
        return self._probes[feature]

    def _probe_hil(self) -> str | None:
        if self.options.external and self.options.bus is None and not python_can_configured():
            return ("no bench: --hil-controller external needs the bus the board is on: "
                    "--hil-bus SPEC (e.g. socketcan:can0) or python-can's configuration")
        if self.options.external and self.options.bus is not None and is_virtual(
            self.options.bus
        ):
            return ("no bench: an external controller cannot be on the in-process virtual bus; "
                    "name its bus with --hil-bus SPEC")
        return None

    def _probe_realtime(self) -> str | None:
        if self.options.fast:
            return "needs the real-time clock: run with --hil-realtime (this session runs " \
                "simulated time)"
        return None

    def _probe_vcan(self) -> str | None:
        if os.environ.get("VBS_REQUIRE_VCAN") == "1":
            return None  # the guest-kernel stage: a missing vcan0 must fail, not skip
        channel = os.environ.get("VBS_VCAN_CHANNEL", "vcan0")
        why = probe_socketcan(channel)
        return None if why is None else f"needs SocketCAN {channel}: {why}; run `make test-vcan`"

    def _probe_hardware(self) -> str | None:
        if self.adapter is not None:
            return None
        bus = self.options.bus or "the in-process virtual bus"
        return (f"needs a real CAN adapter: --hil-bus names none (this session runs on {bus}) "
                "and none was detected (no physical SocketCAN interface, no CANable on USB)")

    def _probe_stub(self) -> str | None:
        if self.options.external:
            return ("characterises the firmware stub's own controllers; the controller under "
                    "test is external (--hil-controller external)")
        return None

    @property
    def adapter(self) -> str | None:
        """The real adapter of this session: named by ``--hil-bus``, else the first detected."""
        if is_adapter(self.options.bus):
            return self.options.bus
        if self._detected is None:
            self._detected = detect_adapters()
        return self._detected[0] if self._detected else None

    # -- runs ----------------------------------------------------------------------------

    def controller_for(self, item: pytest.Item, requested: str | None) -> str:
        """The test's own controller unless the session names one (not in ``stub`` tests)."""
        if item.get_closest_marker("stub") is not None:
            return requested or "kf"
        return self.options.controller or requested or "kf"

    def bus_for(self, item: pytest.Item) -> str | None:
        """The bus spec of a run of ``item`` (None: a fresh in-process virtual channel)."""
        if item.get_closest_marker("hardware") is not None and not is_adapter(self.options.bus):
            return self.adapter
        if self.options.bus == "virtual":
            return None
        return self.options.bus

    def lock_spec(self, spec: str | None, controller: str) -> str | None:
        """The spec to lock for a run on ``spec``, or None if the run needs no lock."""
        if spec is None and controller == "external":
            spec = python_can_configured()
        return spec if needs_lock(spec) else None

    def fresh_virtual_channel(self) -> str:
        return f"vbs-hil-{self.worker or 'main'}-{os.getpid()}-{next(self._channels)}"

    def artefact_dir(self, item: pytest.Item) -> Path | None:
        """``--hil-out``'s folder for ``item`` (None: the test's ``tmp_path``)."""
        if self.options.out is None:
            return None
        parts = [p for p in re.split(r"::|/|\\", item.nodeid) if p]
        return self.options.out.joinpath(*(safe_component(p) for p in parts))


#: Where the plugin's state lives: ``config.stash[HIL_SESSION]``.
HIL_SESSION = pytest.StashKey[HilSession]()


def get_session(config: pytest.Config) -> HilSession:
    """The session's :class:`HilSession` (set up in ``pytest_configure``)."""
    return config.stash[HIL_SESSION]
