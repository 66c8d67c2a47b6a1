"""The fixtures a HIL test asks for.

- ``hil_run``: run a scenario against the controller under test and get a :class:`HilResult`.
- ``hil_measure``: judge a value of the test's own as a check (reported like the bench's).
- ``hil_link``: the bench's end of the bus with the controller under test on it, and
  :meth:`HilLink.play` to send it frames (for tests that drive the controller themselves).
- ``hil_bus``: a plain python-can bus per the options, no controller started.
- ``hil_scenario``, ``hil_plant``: load a scenario; build the plant of a profile or scenario.
- ``hil_options``: the session's :class:`HilOptions`.

Every run uses the session's bus, clock and seed; a run on a shared interface (a real adapter,
vcan, a multicast group) holds that interface's lock for as long as it uses it.
"""

from __future__ import annotations

import contextlib
import dataclasses
import shutil
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

import can
import pytest

from firmware_stub.controllers import DEFAULT_FILL_RATE_LBF_PER_S, DEFAULT_VENT_RATE_LBF_PER_S
from hil.bus import open_bus
from hil.checks import Measurement
from hil.faults import FaultSchedule, FaultWindow, parse_fault
from hil.plant.model import PlantModel
from hil.plant.profile import load_plant_profile
from hil.protocol import load_codec
from hil.pytest_plugin.options import HilOptions
from hil.pytest_plugin.player import HilLink
from hil.pytest_plugin.result import CheckedMeasurement, HilResult, checks_of, limit_from
from hil.pytest_plugin.session import HilSession, get_session, safe_component
from hil.runner.controller import SLCAN_PTY, StubSettings, open_bench_bus
from hil.runner.run import RunOptions, prepare, run_unstalled
from hil.scenarios import Scenario, load_scenario

#: RunOptions a test may pass to ``hil_run`` besides the named arguments; the clock, the bus,
#: the output folder and the seed come from the session.
PASS_THROUGH = frozenset({
    "bus_log", "controller_latency_s", "reply_timeout_s", "kf_fill_rate_lbf_per_s",
    "kf_vent_rate_lbf_per_s",
})
#: The marker that adds faults to every ``hil_run`` of a test.
FAULT_MARK = "hil_fault"
SESSION_OWNED = {"fast": "--hil-fast/--hil-realtime", "bus": "--hil-bus",
                 "out_dir": "--hil-out", "stop": None}


@contextlib.contextmanager
def _bench(
    session: HilSession, item: pytest.Item, spec: str | None, controller: str
) -> Iterator[None]:
    """Around one use of the bus: the interface's lock, and for an external controller the
    watchdog gap and the bench's ``pytest_hil_prepare_controller`` first."""
    with session.interface_lock(spec, controller):
        if controller == "external":
            session.before_external(item, spec)
        try:
            yield
        finally:
            if controller == "external":
                session.after_external()


@pytest.fixture(scope="session")
def hil_options(pytestconfig: pytest.Config) -> HilOptions:
    """The session's bench options (bus, controller, clock, seed, out, dashboard)."""
    return get_session(pytestconfig).options


@pytest.fixture
def hil_run(request: pytest.FixtureRequest) -> Callable[..., HilResult]:
    """Run a scenario on the bench: ``result = hil_run("paper-step", controller="kf",
    deadband_lbf=1.25)``.

    Arguments of the returned function:
        scenario: a scenario name (``paper-step``, ``payload-change``, ...), path or Scenario.
        controller: ``ma`` or ``kf`` (the firmware stub) or ``external``; ``--hil-controller``
            overrides it, except in tests marked ``stub``.
        deadband_lbf: the deadband (default: the scenario's).
        seed: added to ``--hil-seed`` (so a test can run several seeds and the session can
            shift them all).
        duration_s: cut the scenario short.
        limits: check name -> bound, over the defaults, the scenario's and ``pytest_hil_limits``.
        plant: a plant profile over the scenario's.
        faults: timed faults over the scenario's, as ``KIND@START[+DURATION][:k=v,...]``
            strings or :class:`hil.faults.FaultWindow` s (``hil faults`` lists the kinds);
            a test marked ``@pytest.mark.hil_fault("sensor.stuck@100+20", ...)`` adds those to
            every run it makes (a fault matrix: one ``pytest.param`` per kind with the mark).
        bus_log, controller_latency_s, reply_timeout_s, kf_fill_rate_lbf_per_s,
        kf_vent_rate_lbf_per_s: as in :class:`hil.runner.run.RunOptions`.

    Each run writes ``report.json``, ``trace.csv`` and ``bus.blf`` into its own folder in the
    test's artefact folder (``--hil-out``/<test id>/, else the test's ``tmp_path``), named by
    :attr:`HilResult.label`.
    """
    session = get_session(request.config)
    item = request.node
    checks = checks_of(item)
    folders: list[Path] = []

    def test_folder() -> Path:
        if not folders:
            folder = session.artefact_dir(item)
            if folder is None:
                folder = request.getfixturevalue("tmp_path")
            elif folder.exists():
                shutil.rmtree(folder)  # a previous session's files of this test
            folders.append(Path(folder))
        return folders[0]

    def run(
        scenario: str | Path | Scenario = "paper-step",
        *,
        controller: str | None = None,
        deadband_lbf: float | None = None,
        seed: int = 0,
        duration_s: float | None = None,
        limits: dict[str, float] | None = None,
        plant: str | None = None,
        faults: Iterable[str | FaultWindow] = (),
        **options: Any,
    ) -> HilResult:
        for name in options:
            if name in SESSION_OWNED:
                how = SESSION_OWNED[name]
                raise TypeError(f"hil_run: {name} is the session's"
                                + (f": set it with {how}" if how else ""))
            if name not in PASS_THROUGH:
                raise TypeError(f"hil_run got an unexpected argument {name!r}; it takes "
                                f"{', '.join(sorted(PASS_THROUGH))} besides the named ones")
        kind = session.controller_for(item, controller)
        run_seed = session.options.seed + int(seed)
        base = RunOptions(
            scenario=scenario, controller=kind, deadband_lbf=deadband_lbf,
            fast=session.options.fast, bus=session.bus_for(item), seed=run_seed,
            duration_s=duration_s, plant=plant, faults=test_faults(item, faults),
            **{"dbc": session.options.dbc, "mapping": session.options.mapping, **options})
        loaded, deadband = prepare(base)
        bench_limits = item.config.hook.pytest_hil_limits(
            item=item, scenario=loaded.name, controller=kind, deadband_lbf=deadband) or {}
        # The scenario's name is the user's text: one safe file name, inside the test's folder.
        label = safe_component(f"{loaded.name}-{kind}-{deadband:g}lbf-seed{run_seed}")
        out_dir = test_folder() / label
        for n in range(2, 1000):
            if not out_dir.exists():
                break
            out_dir = test_folder() / f"{label}-{n}"
        opts = dataclasses.replace(
            base, bench_limits=session.options.limits, limits={**bench_limits, **(limits or {})},
            out_dir=out_dir, bus_kwargs=session.bus_kwargs_for(base.bus),
            stub_start_timeout_s=session.options.stub_start_timeout_s)
        with _bench(session, item, opts.bus, kind), _dashboard(request.config, session) as on_loop:
            raw = run_unstalled(opts, on_loop=on_loop, on_scheduling=_warn_scheduling)
        clock = "fast clock" if opts.fast else "real time"
        description = (f"hil run {loaded.name} (controller {kind}, deadband ±{deadband:g} lbf, "
                       f"seed {run_seed}, {clock}, bus {raw.report['bus']['spec']})")
        entry = checks.add_run(out_dir.name, description, raw)
        return HilResult(raw, out_dir.name, description, entry)

    return run


def test_faults(item: pytest.Item, faults: Iterable[str | FaultWindow]) -> FaultSchedule:
    """The faults of one ``hil_run``: the test's ``hil_fault`` marks (closest first), then its
    ``faults=`` argument; every string parsed (a bad one is a ConfigError naming it)."""
    windows: list[FaultWindow] = []
    for mark in item.iter_markers(FAULT_MARK):
        for spec in mark.args:
            windows.append(spec if isinstance(spec, FaultWindow)
                           else parse_fault(str(spec), f"@pytest.mark.{FAULT_MARK}({spec!r})"))
    if isinstance(faults, str | FaultWindow):
        faults = [faults]
    for spec in faults:
        windows.append(spec if isinstance(spec, FaultWindow)
                       else parse_fault(str(spec), f"hil_run(faults=[{spec!r}])"))
    return FaultSchedule(tuple(windows))
class HilSchedulingWarning(UserWarning):
    """The OS refused the real-time scheduling a real-time run asked for."""


def _warn_scheduling(notes: list[str]) -> None:
    """A refusal, in pytest's warnings summary (once per message, however many runs)."""
    import warnings

    from hil.runner.realtime import GRANT_HINT, refused

    for note in refused(notes):
        warnings.warn(HilSchedulingWarning(f"{note}; {GRANT_HINT}"), stacklevel=2)


@contextlib.contextmanager
def _dashboard(config: pytest.Config, session: HilSession) -> Iterator[Callable | None]:
    """With ``--hil-dashboard`` (and a terminal of our own), a live view of the run."""
    if not session.options.dashboard or session.worker:
        yield None
        return
    from rich.console import Console

    capture = config.pluginmanager.getplugin("capturemanager")
    with capture.global_and_fixture_disabled() if capture else contextlib.nullcontext():
        console = Console()
        if console.is_terminal:
            from hil.dashboard import Dashboard

            view = Dashboard(console, keys=False)  # no key reading: pytest owns standard input
        else:
            from hil.cli.run import ProgressLines

            view = ProgressLines(console)
        try:
            yield view.attach
        finally:
            view.close()


@pytest.fixture
def hil_measure(request: pytest.FixtureRequest) -> Callable[..., CheckedMeasurement]:
    """Judge a value of the test's own: ``hil_measure("filter.lag_s", lag, "s", at_most=0.3)``.

    The check goes into the JUnit properties and the failure summaries like the bench's own,
    and the returned measurement is true when it passed and prints as its summary, so
    ``assert m`` says what broke. Arguments: name, value, unit, then ``at_most`` or
    ``at_least`` (neither: information only), ``at_s`` (when in the run), ``detail``.
    """
    checks = checks_of(request.node)

    def measure(
        name: str, value: float, unit: str, *, at_most: float | None = None,
        at_least: float | None = None, at_s: float | None = None, detail: str = "",
        **extra: Any,
    ) -> CheckedMeasurement:
        limit = limit_from(at_most, at_least, f"hil_measure({name!r})")
        m = CheckedMeasurement.of(
            Measurement.judge(name, value, unit, limit, at_s=at_s, detail=detail, **extra))
        checks.add_own(m)
        return m

    return measure


@pytest.fixture
def hil_link(request: pytest.FixtureRequest) -> Iterator[Callable[..., HilLink]]:
    """The bench's end of the bus with the controller under test on it:
    ``with hil_link(controller="ma") as link: playback = link.play(frames)``.

    Arguments: ``controller`` (overridden by ``--hil-controller`` as in ``hil_run``),
    ``deadband_lbf`` (the stub's until a Setpoint frame brings one), the Kalman model rates.
    Leaving the ``with`` block (or the end of the test) stops the stub, shuts the bus down and
    releases the interface; close a link before opening the next on a shared interface, or the
    two controllers answer each other's frames.
    """
    session = get_session(request.config)
    item = request.node
    stack = contextlib.ExitStack()

    def link(
        controller: str | None = None, *, deadband_lbf: float = 5.0,
        kf_fill_rate_lbf_per_s: float = DEFAULT_FILL_RATE_LBF_PER_S,
        kf_vent_rate_lbf_per_s: float = DEFAULT_VENT_RATE_LBF_PER_S,
    ) -> HilLink:
        kind = session.controller_for(item, controller)
        settings = StubSettings(kind if kind != "external" else "kf", deadband_lbf,
                                kf_fill_rate_lbf_per_s, kf_vent_rate_lbf_per_s)
        spec = session.bus_for(item)
        own = contextlib.ExitStack()
        own.enter_context(_bench(session, item, spec, kind))
        codec = load_codec(session.options.dbc, session.options.mapping)
        settings = dataclasses.replace(settings, dbc=str(codec.path),
                                       mapping=str(codec.mapping_path))
        try:
            bus, controller_under_test, used = open_bench_bus(
                spec, kind, settings, codec, bus_kwargs=session.bus_kwargs_for(spec),
                stub_start_timeout_s=session.options.stub_start_timeout_s)
        except BaseException:
            own.close()
            raise
        opened = HilLink(bus, codec, used, controller_under_test, kind,
                         fast=session.options.fast, on_close=own.close)
        stack.callback(opened.close)
        return opened

    with stack:
        yield link


@pytest.fixture
def hil_bus(request: pytest.FixtureRequest) -> Iterator[can.BusABC]:
    """An open python-can bus per ``--hil-bus`` (default: a fresh in-process virtual channel of
    this test's own), with no controller started by the bench. On a shared interface the test
    holds its lock until the end."""
    session = get_session(request.config)
    spec = session.bus_for(request.node)
    if spec == SLCAN_PTY:
        pytest.skip("--hil-bus slcan-pty: the pseudo-terminal is made by the firmware stub, so "
                    "there is no bus without it; use hil_link")
    external = session.options.external
    if spec is None and not external:
        spec = f"virtual:{session.fresh_virtual_channel()}"
    with _bench(session, request.node, spec, session.options.controller or ""):
        bus = open_bus(spec, **session.bus_kwargs_for(spec))
        try:
            yield bus
        finally:
            bus.shutdown()


@pytest.fixture
def hil_scenario() -> Callable[..., Scenario]:
    """Load a scenario by name or path, with fields replaced:
    ``hil_scenario("payload-change", duration_s=120)``."""

    def load(name: str | Path = "paper-step", **changes: Any) -> Scenario:
        scenario = load_scenario(name)
        return dataclasses.replace(scenario, **changes) if changes else scenario

    return load


@pytest.fixture
def hil_plant() -> Callable[..., PlantModel]:
    """Build the plant: ``hil_plant("paper")`` from a profile, or ``hil_plant(scenario)`` with
    the scenario's profile and disturbances."""

    def build(profile: str | Path | Scenario = "paper") -> PlantModel:
        if isinstance(profile, Scenario):
            return PlantModel(load_plant_profile(profile.plant), profile.disturbances)
        return PlantModel(load_plant_profile(profile))

    return build
