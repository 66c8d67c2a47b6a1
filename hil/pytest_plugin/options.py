"""The plugin's options: the ``hil`` group on the command line, each also an ini setting.

A command-line option wins over its ini setting, which wins over the bench config
(``vbs-hil.toml`` or ``[tool.vbs-hil]``, :mod:`hil.benchconfig`, found from the directory pytest
was started in upward), which wins over the default. The bench config also gives the bus's
``can.Bus`` keywords (bit rates, FD, a driver's own; only for the bus it names, as ``hil run
--bus``), limits for every run (below
``pytest_hil_limits`` and a test's own) and the stub's start-up timeout. Every value goes
through one parser that raises :class:`pytest.UsageError` with the option, the value and what is
allowed, so a typo stops the session before the first test instead of failing every test.

==================  =================  =========================================================
option              ini                meaning
==================  =================  =========================================================
``--hil-bus``       ``hil_bus``        bus spec (``virtual``, ``slcan-pty``, ``socketcan:can0``,
                                       ...); default: a fresh in-process virtual channel per run
``--hil-controller``  ``hil_controller``  ``ma``, ``kf`` or ``external``; default: each test's own
``--hil-fast`` /    ``hil_clock``      simulated time in lock-step (default) or wall-clock time
``--hil-realtime``
``--hil-seed``      ``hil_seed``       the session's noise seed (a test's ``seed=k`` adds k)
``--hil-out``       ``hil_out``        keep every test's artefacts under this folder
``--hil-dashboard`` ``hil_dashboard``  show the live dashboard while a run goes
``--hil-lock-timeout``  ``hil_lock_timeout``  seconds to wait for a shared interface
                                       another session holds, then error (default 600)
==================  =================  =========================================================
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import pytest

from hil.benchconfig import CLOCKS, DEFAULT_STUB_START_TIMEOUT_S, load_bench_config
from hil.bus import SPECIAL_BUSES, BusSpecError, parse_bus_spec
from hil.errors import ConfigError
from hil.pytest_plugin.locks import DEFAULT_TIMEOUT_S, parse_timeout
from hil.runner.controller import CONTROLLERS


def parse_bus(text: str) -> str:
    """A bus spec as ``hil run --bus`` takes it (``virtual`` alone: a fresh channel per run)."""
    text = text.strip()
    if text in SPECIAL_BUSES:
        return text
    try:
        return str(parse_bus_spec(text))
    except BusSpecError as error:
        raise pytest.UsageError(f"--hil-bus / hil_bus: {error}") from None


def parse_controller(text: str) -> str:
    text = text.strip().lower()
    if text not in CONTROLLERS:
        raise pytest.UsageError(
            f"--hil-controller / hil_controller: got {text!r}; expected one of "
            f"{', '.join(CONTROLLERS)} (ma/kf: the firmware stub; external: a board on the bus)"
        )
    return text


def parse_clock(text: str) -> str:
    text = text.strip().lower()
    if text not in CLOCKS:
        raise pytest.UsageError(
            f"hil_clock: got {text!r}; expected fast (simulated time) or realtime (wall clock)"
        )
    return text


def parse_seed(text: str) -> int:
    try:
        seed = int(str(text).strip(), 0)
    except ValueError:
        raise pytest.UsageError(
            f"--hil-seed / hil_seed: got {text!r}; expected a whole number >= 0"
        ) from None
    if seed < 0:
        raise pytest.UsageError(f"--hil-seed / hil_seed: got {seed}; expected a number >= 0")
    return seed


def parse_lock_timeout(text: str) -> float:
    try:
        return parse_timeout(text)
    except ValueError as error:
        raise pytest.UsageError(f"--hil-lock-timeout / hil_lock_timeout: {error}") from None


@dataclass(frozen=True)
class HilOptions:
    """The session's bench options, resolved from the command line, the ini file and defaults.

    Attributes:
        bus: the bus spec, or None for a fresh in-process virtual channel per run.
        controller: the controller under test for every test, or None: each test's own.
        clock: ``fast`` or ``realtime``.
        seed: the session's seed.
        out: where every test's artefacts are kept, or None (each test's ``tmp_path``).
        dashboard: show the live dashboard during runs.
        lock_timeout_s: how long to wait for a shared interface another session holds.
        dbc, mapping: the controller's DBC and the mapping of the bench's roles onto it (None:
            ``fixtures/vbs.dbc`` and ``fixtures/vbs.toml``).
        bus_kwargs: more ``can.Bus`` keywords for the bench's bus (the bench config's).
        limits: check name -> bound for every run (the bench config's).
        stub_start_timeout_s: how long the firmware stub process may take to come up.
        bench_config: the bench config file read, if any.
    """

    bus: str | None = None
    controller: str | None = None
    clock: str = "fast"
    seed: int = 0
    out: Path | None = None
    dashboard: bool = False
    lock_timeout_s: float = DEFAULT_TIMEOUT_S
    dbc: Path | None = None
    mapping: Path | None = None
    bus_kwargs: dict = field(default_factory=dict)
    limits: dict = field(default_factory=dict)
    stub_start_timeout_s: float = DEFAULT_STUB_START_TIMEOUT_S
    bench_config: Path | None = None

    @property
    def fast(self) -> bool:
        return self.clock == "fast"

    @property
    def external(self) -> bool:
        return self.controller == "external"

    def describe(self) -> str:
        """One line for the report header."""
        bus = self.bus or "in-process virtual bus, a channel per run"
        controller = self.controller or "each test's own (stub ma/kf)"
        clock = "fast (simulated time)" if self.fast else "realtime (wall clock)"
        return f"bus {bus}; controller {controller}; clock {clock}; seed {self.seed}"


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("hil", "vbs-hil bench (hardware-in-the-loop)")
    group.addoption(
        "--hil-bus", dest="hil_bus", metavar="SPEC", type=parse_bus, default=None,
        help="bench bus: virtual (a fresh in-process channel per run, the default), slcan-pty, "
        "socketcan:can0, slcan:/dev/ttyACM0@500000, udp_multicast:239.74.163.2, ... "
        "(ini: hil_bus)")
    group.addoption(
        "--hil-controller", dest="hil_controller", type=parse_controller, default=None,
        metavar="{" + ",".join(CONTROLLERS) + "}",
        help="controller under test for every test: ma/kf start the firmware stub, external is "
        "a board already on the bus (default: each test's own; ini: hil_controller)")
    group.addoption(
        "--hil-fast", dest="hil_fast", action="store_true", default=False,
        help="simulated time in lock-step with the controller (the default; ini: hil_clock)")
    group.addoption(
        "--hil-realtime", dest="hil_realtime", action="store_true", default=False,
        help="wall-clock real time, as a real board needs (ini: hil_clock = realtime)")
    group.addoption(
        "--hil-seed", dest="hil_seed", type=parse_seed, default=None, metavar="N",
        help="noise seed of the session; a test's seed=k runs seed N+k (default 0; ini: hil_seed)")
    group.addoption(
        "--hil-out", dest="hil_out", type=Path, default=None, metavar="DIR",
        help="keep each test's report.json, trace.csv and bus log under DIR/<test id>/ "
        "(default: the test's tmp_path; ini: hil_out)")
    group.addoption(
        "--hil-dashboard", dest="hil_dashboard", action="store_true", default=None,
        help="show the live dashboard while a run goes (not under xdist; ini: hil_dashboard)")
    group.addoption(
        "--hil-lock-timeout", dest="hil_lock_timeout", type=parse_lock_timeout, default=None,
        metavar="SECONDS",
        help="how long a test waits for a shared interface (an adapter, vcan) that another "
        f"session holds before it errors naming the holder (default {DEFAULT_TIMEOUT_S:g}; "
        "ini: hil_lock_timeout)")

    group.addoption(
        "--hil-dbc", dest="hil_dbc", type=Path, default=None, metavar="FILE",
        help="the controller's DBC (default: fixtures/vbs.dbc; ini: hil_dbc)")
    group.addoption(
        "--hil-mapping", dest="hil_mapping", type=Path, default=None, metavar="FILE",
        help="TOML mapping of the bench's roles onto the DBC (default: fixtures/vbs.toml; "
        "ini: hil_mapping)")
    parser.addini("hil_dbc", "vbs-hil: the controller's DBC (see --hil-dbc)", default="")
    parser.addini("hil_mapping", "vbs-hil: the mapping onto the DBC (see --hil-mapping)",
                  default="")

    parser.addini("hil_bus", "vbs-hil: bench bus spec (see --hil-bus)", default="")
    parser.addini("hil_controller", "vbs-hil: controller under test (see --hil-controller)",
                  default="")
    # No default of its own: unset, the bench config's clock applies, else fast.
    parser.addini("hil_clock", "vbs-hil: fast or realtime (see --hil-fast/--hil-realtime; "
                  "default fast)", default="")
    parser.addini("hil_seed", "vbs-hil: the session's noise seed (see --hil-seed)", default="0")
    parser.addini("hil_out", "vbs-hil: artefact folder, relative to the ini file (see --hil-out)",
                  default="")
    parser.addini("hil_dashboard", "vbs-hil: show the live dashboard (see --hil-dashboard)",
                  type="bool", default=False)
    parser.addini("hil_lock_timeout", "vbs-hil: seconds to wait for a shared interface "
                  "(see --hil-lock-timeout)", default="")


def resolve_options(config: pytest.Config) -> HilOptions:
    """The session's options; raises :class:`pytest.UsageError` for a bad value."""

    def ini(name: str) -> str:
        return str(config.getini(name) or "").strip()

    try:
        bench = load_bench_config(config.invocation_params.dir)
    except ConfigError as error:
        raise pytest.UsageError(f"bench config: {error}") from None

    def from_bench(key: str) -> str:
        setting = bench.settings.get(key)
        return "" if setting is None or setting.source == "default" else str(setting.value)

    # The option, then the ini file, over the bench config's bus; the file's bus keywords
    # only for its own bus (BenchConfig.override_bus, as hil run --bus).
    bus, source = config.getoption("hil_bus"), "--hil-bus"
    if bus is None and ini("hil_bus"):
        bus, source = parse_bus(ini("hil_bus")), "hil_bus"
    bench.override_bus(bus, source)
    bus = parse_bus(bench.value("bus")) if bench.value("bus") is not None else None
    controller = config.getoption("hil_controller")
    if controller is None and (ini("hil_controller") or from_bench("controller")):
        controller = parse_controller(ini("hil_controller") or from_bench("controller"))
    fast, realtime = config.getoption("hil_fast"), config.getoption("hil_realtime")
    if fast and realtime:
        raise pytest.UsageError("--hil-fast and --hil-realtime exclude each other: choose one")
    clock = ("fast" if fast else "realtime" if realtime
             else parse_clock(ini("hil_clock") or from_bench("clock") or "fast"))
    seed = config.getoption("hil_seed")
    if seed is None:
        seed = parse_seed(ini("hil_seed") or "0")
    out = config.getoption("hil_out")
    if out is None and ini("hil_out"):
        base = config.inipath.parent if config.inipath else config.rootpath
        out = base / ini("hil_out")
    if out is None and from_bench("out"):
        out = Path(from_bench("out"))
    if out is not None:
        out = Path(out).absolute()
        if out.exists() and not out.is_dir():
            raise pytest.UsageError(f"--hil-out / hil_out: {out} exists and is not a folder")
    dashboard = config.getoption("hil_dashboard")
    if dashboard is None:
        dashboard = bool(config.getini("hil_dashboard"))
    lock_timeout_s = config.getoption("hil_lock_timeout")
    if lock_timeout_s is None:
        lock_timeout_s = parse_lock_timeout(ini("hil_lock_timeout") or str(DEFAULT_TIMEOUT_S))
    protocol = {}
    for name in ("dbc", "mapping"):
        value = config.getoption(f"hil_{name}")
        if value is None and ini(f"hil_{name}"):
            base = config.inipath.parent if config.inipath else config.rootpath
            value = base / ini(f"hil_{name}")
        if value is None:  # the bench config's, relative to its file (as hil run reads it)
            value = bench.value(name)
        protocol[name] = Path(value).absolute() if value is not None else None
    if protocol["dbc"] is not None or protocol["mapping"] is not None:
        from hil.errors import HilError
        from hil.protocol import load_codec

        try:  # once per session, before any test: a bad mapping is one usage error
            load_codec(protocol["dbc"], protocol["mapping"])
        except HilError as error:
            raise pytest.UsageError(f"--hil-dbc / --hil-mapping: {error}") from None
    return HilOptions(bus=bus, controller=controller, clock=clock, seed=seed, out=out,
                      dashboard=dashboard, lock_timeout_s=lock_timeout_s,
                      bus_kwargs=bench.bus_kwargs(), limits=bench.limits,
                      stub_start_timeout_s=bench.value("stub_start_timeout_s"),
                      bench_config=bench.path, **protocol)
