"""One bench run from options to files: ``run_bench(RunOptions(...)) -> RunResult``.

Opens the bus, puts the controller under test on it, runs the closed loop, judges the record and
writes ``report.json``, ``trace.csv`` and the bus log into the output folder. Whatever happens
(Ctrl-C, SIGTERM, a controller that dies, a bus error) the files hold everything recorded until
then; until the run has been judged, ``report.json`` says ``incomplete``
(:mod:`hil.runner.recorder`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import math
import os
import platform
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from firmware_stub.controllers import DEFAULT_FILL_RATE_LBF_PER_S, DEFAULT_VENT_RATE_LBF_PER_S
from hil.benchconfig import DEFAULT_STUB_START_TIMEOUT_S
from hil.bus.open import SPECIAL_BUSES, opened_as, parse_bus_spec
from hil.checks import Measurement, Outcome, Verdict, evaluate, verdict
from hil.errors import ConfigError
from hil.faults.bus import check_seams, with_faults
from hil.faults.parse import check_fits
from hil.faults.plant import wrap_plant
from hil.faults.schedule import FaultSchedule
from hil.faults.sensor import wrap_sensor
from hil.files import check_bus_log_name
from hil.plant.model import PlantModel
from hil.plant.profile import load_plant_profile
from hil.protocol import Codec, load_codec
from hil.runner.controller import StubSettings, open_bench_bus, resolve_link
from hil.runner.loop import (
    CONTROLLER_LATENCY_S,
    REPLY_TIMEOUT_S,
    ClosedLoop,
    LoopOptions,
    LoopResult,
)
from hil.runner.realtime import (
    configure_realtime,
    gc_paused,
    one_core,
    restore_scheduling,
    short_gil_switch,
)
from hil.runner.recorder import FAST_TRACE_BATCH_ROWS, TRACE_BATCH_ROWS, Recorder
from hil.scenarios import Scenario, check_run_fits, load_scenario
from hil.sensors.loadcell import LoadCell

REPORT_SCHEMA = "vbs-hil/report/1"


@dataclass(frozen=True)
class RunOptions:
    """Everything ``hil run`` can be told.

    Attributes:
        scenario: a scenario name or path, or a loaded :class:`Scenario`.
        controller: ``ma``, ``kf`` (the firmware stub) or ``external``.
        deadband_lbf: the deadband sent to the controller (default: the scenario's).
        fast: simulated time (True) or real time (False).
        bus: a bus spec (``virtual:x``, ``slcan-pty``, ``udp_multicast:...``, ``socketcan:...``),
            or None for the in-process link (stub controllers) or python-can's own
            configuration (external controllers).
        link: where a stub controller runs (:data:`hil.runner.controller.LINKS`): ``lockstep``
            (stepped in the bench's thread, the default of a fast run with no bus), ``thread``
            (on python-can's virtual bus) or ``process`` (on ``bus``); None picks the default.
        seed: the load cell's noise seed.
        duration_s: cut the scenario short.
        out_dir: where to write the files; None writes none.
        bus_log: the bus log's file name (its suffix picks python-can's writer).
        controller_latency_s: fast mode: when after each sample the reply takes effect.
        limits: check name → bound, over the scenario's and the defaults (``--limit``, a test's).
        bench_limits: check name → bound of the bench config, over the defaults and under the
            scenario's: a scenario's stricter limit is never loosened by a bench-wide one.
        plant: a plant profile name or path over the scenario's.
        overrides: study parameters by name (``fill_rate_factor``, ``noise_sigma_lbf``, ...:
            :mod:`hil.study.parameters`), applied over the plant profile and these options.
        kf_fill_rate_lbf_per_s, kf_vent_rate_lbf_per_s: the stub's Kalman model rates.
        faults: timed faults over the scenario's own (:mod:`hil.faults`).
        dbc, mapping: the controller's DBC and the mapping of the bench's roles onto it
            (default: ``fixtures/vbs.dbc`` and ``fixtures/vbs.toml``); a stub speaks them too.
        bus_kwargs: more ``can.Bus`` keywords for the bench's bus (bit rates, FD, a driver's
            own), from the bench config (:mod:`hil.benchconfig`).
        stub_start_timeout_s: how long the firmware stub process may take to come up.
    """

    scenario: str | Path | Scenario = "paper-step"
    controller: str = "kf"
    deadband_lbf: float | None = None
    fast: bool = True
    bus: str | None = None
    link: str | None = None
    seed: int = 0
    duration_s: float | None = None
    out_dir: Path | None = None
    bus_log: str = "bus.blf"
    controller_latency_s: float = CONTROLLER_LATENCY_S
    reply_timeout_s: float = REPLY_TIMEOUT_S
    limits: dict[str, float] = field(default_factory=dict)
    bench_limits: dict[str, float] = field(default_factory=dict)
    plant: str | None = None
    overrides: Mapping[str, float] = field(default_factory=dict)
    kf_fill_rate_lbf_per_s: float = DEFAULT_FILL_RATE_LBF_PER_S
    kf_vent_rate_lbf_per_s: float = DEFAULT_VENT_RATE_LBF_PER_S
    faults: FaultSchedule = field(default_factory=FaultSchedule)
    dbc: str | Path | None = None
    mapping: str | Path | None = None
    bus_kwargs: dict[str, Any] = field(default_factory=dict)
    stub_start_timeout_s: float = DEFAULT_STUB_START_TIMEOUT_S


@dataclass
class RunResult:
    """The outcome of one run."""

    verdict: Verdict
    measurements: list[Measurement]
    report: dict[str, Any]
    loop: LoopResult
    out_dir: Path | None
    #: Why the run's files are incomplete (a full disk), if they are; the verdict is then no pass.
    write_error: str | None = None

    @property
    def passed(self) -> bool:
        return self.verdict is Verdict.PASS

    def check(self, name: str) -> Measurement:
        """The measurement called ``name``."""
        for m in self.measurements:
            if m.name == name:
                return m
        raise KeyError(f"no check named {name!r}; checks: "
                       f"{', '.join(m.name for m in self.measurements)}")

    def failures(self) -> list[Measurement]:
        return [m for m in self.measurements if m.outcome is Outcome.FAIL]

    def summary(self) -> str:
        """The verdict and every failed check, one per line."""
        lines = [f"verdict: {self.verdict.value}"]
        lines += [f"  {m.summary()}" for m in self.failures()]
        return "\n".join(lines)


def prepare(options: RunOptions) -> tuple[Scenario, float]:
    """The scenario (with the duration cut applied) and the deadband to run."""
    scenario = (
        options.scenario if isinstance(options.scenario, Scenario)
        else load_scenario(options.scenario)
    )
    if options.duration_s is not None:
        if not options.duration_s > 0:
            raise ConfigError(f"got {options.duration_s:g}; expected a duration > 0 s",
                              field="--duration")
        scenario = dataclasses.replace(
            scenario, duration_s=min(scenario.duration_s, options.duration_s))
    if options.plant is not None:
        scenario = dataclasses.replace(scenario, plant=str(options.plant))
    deadband = scenario.deadband_lbf if options.deadband_lbf is None else options.deadband_lbf
    if not (deadband > 0 and math.isfinite(deadband)):
        raise ConfigError(f"got {deadband!r}; expected a deadband > 0 lbf", field="--deadband")
    return scenario, float(deadband)


def run_faults(scenario: Scenario, options: RunOptions) -> FaultSchedule:
    """The run's faults: the scenario's, then those of ``options`` (the command line's, a
    test's)."""
    return FaultSchedule((*scenario.faults, *options.faults))


def run_bench(
    options: RunOptions,
    *,
    stop: threading.Event | None = None,
    on_loop: Callable[[ClosedLoop], None] | None = None,
    on_scheduling: Callable[[list[str]], None] | None = None,
) -> RunResult:
    """Run one scenario against one controller; see :class:`RunOptions`.

    Args:
        stop: set it to end the run early (the report then says ``aborted``).
        on_loop: called with the loop just before it starts (a dashboard attaches here).
        on_scheduling: real time: called with what the OS granted (SCHED_FIFO, affinity, one
            sentence each) just before the loop starts, so a refusal is said at once.

    Raises:
        ConfigError, BusError, ControllerError: setup problems, with a message for the user.
    """
    scenario, deadband = prepare(options)
    profile = load_plant_profile(scenario.plant)
    if options.overrides:  # a study's sampled parameters
        from hil.study.parameters import apply_overrides

        profile, options = apply_overrides(
            profile, options, has_depth_profile=scenario.disturbances.has_depth_profile)
    codec = load_codec(options.dbc, options.mapping)
    if codec.reply_contract == "event" and options.fast:
        raise ConfigError(
            f"{codec.mapping_path}: the reply contract is event (no reply per LoadCell): such a "
            "controller runs in real time only; add --realtime", field="contract.reply")
    faults = run_faults(scenario, options)
    check_fits(faults, scenario.duration_s, fast=options.fast)
    model = wrap_plant(PlantModel(profile, scenario.disturbances), faults)
    sensor = wrap_sensor(LoadCell(profile.loadcell, np.random.default_rng(options.seed)),
                         faults, options.seed, codec)
    # Every setup error before a bus opens or a file is written (docs/reliability.md).
    try:
        check_run_fits(scenario, profile.loadcell.sample_rate_hz, deadband, codec)
    except ConfigError as error:
        if error.field == "duration_s" and options.duration_s is not None:
            raise ConfigError(error.message, field="--duration") from None
        if error.field == "deadband_lbf" and options.deadband_lbf is not None:
            raise ConfigError(error.message, field="--deadband") from None
        raise
    check_bus_log_name(options.bus_log)
    if options.bus is not None and options.bus not in SPECIAL_BUSES:
        parse_bus_spec(options.bus)
    if faults:
        check_seams(faults, options.bus, options.controller, fast=options.fast, codec=codec)
    if not 0 <= options.controller_latency_s <= 1.0:
        raise ConfigError(f"got {options.controller_latency_s * 1e3:g} ms; expected 0 to 1000 ms",
                          field="--latency-ms")
    link = resolve_link(options.link, options.bus, options.controller, options.fast)
    settings = StubSettings(
        options.controller if options.controller != "external" else "kf", deadband,
        options.kf_fill_rate_lbf_per_s, options.kf_vent_rate_lbf_per_s, sensor.period_s,
        dbc=str(codec.path), mapping=str(codec.mapping_path))
    limits = {**options.bench_limits, **scenario.limit_overrides(), **options.limits}
    # Simulated time: bench and stub thread on one core (entered before the stub thread starts,
    # so that it inherits it). In lock-step there is no thread to hand to.
    with one_core() if options.fast and link != "lockstep" else contextlib.nullcontext():
        return _run(options, scenario, deadband, model, sensor, codec, settings, limits, stop,
                    on_loop, faults, link, on_scheduling)


#: A fast run the host stalled (its LoadCells gapped past ``timing.loadcell_gap_max_s``'s
#: limit, so the controller's watchdog may have closed for it: inconclusive) is run again by
#: :func:`run_unstalled`, at most this many more times.
STALL_RERUNS = 2


def stalled(result: RunResult) -> bool:
    """The run is inconclusive because the host stalled it between two LoadCells."""
    return (result.verdict is Verdict.INCONCLUSIVE
            and result.check("timing.loadcell_gap_max_s").outcome is Outcome.FAIL)


def run_unstalled(options: RunOptions, **kwargs: Any) -> RunResult:
    """:func:`run_bench`, run again while a fast run comes back :func:`stalled`.

    On the simulated clock a run is reproducible (its seed decides everything but the wall
    clock), so a run the host left alone judges what a stalled one could not; the result says
    how many runs it took (``report["stalled_runs"]``, the same folder holds the last). A run
    stalled every time stays inconclusive; real time, an external controller (its state is not
    the run's to reset) and a stopped run are never run again."""
    stalls = 0
    stop = kwargs.get("stop")
    # A board keeps its estimator and watchdog state from a stalled run: only the stub, which
    # starts afresh with every run, can be run again.
    again = options.fast and options.controller != "external"
    while True:
        result = run_bench(options, **kwargs)
        if not (again and stalled(result)) or stalls == STALL_RERUNS or (
                stop is not None and stop.is_set()):
            break
        stalls += 1
    if stalls:
        result.report["stalled_runs"] = stalls
    if stalls and options.out_dir is not None:
        _note_stalled_runs(Path(options.out_dir) / "report.json", stalls)
    return result


def _note_stalled_runs(report_path: Path, stalls: int) -> None:
    """Say in the last run's report.json how many runs before it the host stalled."""
    import json

    from hil.runner.recorder import write_json_atomically

    try:
        document = json.loads(report_path.read_text())
        document["stalled_runs"] = stalls
        write_json_atomically(report_path, document)
    except (OSError, ValueError) as error:
        # The verdict in the file is the judged run's and stands; only the note is missing,
        # and a reader must not take the run for one the host never stalled.
        raise ConfigError(f"could not add stalled_runs = {stalls} to it: {error}",
                          source=str(report_path)) from None


def _run(
    options: RunOptions,
    scenario: Scenario,
    deadband: float,
    model: PlantModel,
    sensor: LoadCell,
    codec: Codec,
    settings: StubSettings,
    limits: dict[str, float],
    stop: threading.Event | None,
    on_loop: Callable[[ClosedLoop], None] | None,
    faults: FaultSchedule,
    link: str,
    on_scheduling: Callable[[list[str]], None] | None = None,
) -> RunResult:
    # Files first: a folder that cannot be written must fail before a bus or a stub is up.
    created = _missing_folders(options.out_dir) if options.out_dir else []
    recorder = Recorder(
        options.out_dir, options.bus_log,
        started={**started_report(options, scenario, deadband, limits),
                 "faults": [w.as_dict() for w in faults]},
        faults=faults,
        trace_batch_rows=FAST_TRACE_BATCH_ROWS if options.fast else TRACE_BATCH_ROWS,
    ) if options.out_dir else None
    try:
        bus, controller, bus_used = open_bench_bus(
            options.bus, options.controller, settings, codec, link,
            bus_kwargs=options.bus_kwargs, stub_start_timeout_s=options.stub_start_timeout_s)
    except BaseException:
        if recorder is not None:
            recorder.close()
            _remove_setup_files(recorder, created)  # a run that never started leaves nothing
        raise
    scheduling: list[str] = []
    opened = opened_as(bus)  # what python-can was asked for, before shutdown forgets it
    on_frame = recorder.on_frame if recorder else None
    if faults.of("bus.", "controller."):  # only then: a run without talks to the bus
        bus, on_frame = with_faults(bus, faults, codec, controller, seed=options.seed,
                                    fast=options.fast, log=on_frame)
    try:
        loop = ClosedLoop(
            scenario, model, sensor, bus, codec,
            deadband_lbf=deadband,
            options=LoopOptions(fast=options.fast,
                                controller_latency_s=options.controller_latency_s,
                                reply_timeout_s=options.reply_timeout_s),
            on_frame=on_frame,
            on_sample=recorder.on_sample if recorder else None,
            controller_gone=controller.gone,
            faults=faults,
        )
        loop.limits = limits  # what a dashboard judges its live checks by
        if on_loop is not None:
            on_loop(loop)
        if not options.fast:
            cpus = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
            # The loop thread gets a core to itself where there is more than one.
            scheduling = configure_realtime(pin_cpu=cpus[-1] if len(cpus) > 1 else None)
            if on_scheduling is not None:
                on_scheduling(scheduling)
        try:
            with gc_paused(collect=not options.fast), (
                contextlib.nullcontext() if options.fast else short_gil_switch()
            ):
                result = loop.run(stop)
        finally:
            if not options.fast:
                restore_scheduling()
    finally:
        with contextlib.suppress(Exception):
            controller.stop()
        with contextlib.suppress(Exception):
            bus.shutdown()
        if recorder is not None:
            recorder.close()
    measurements = evaluate(result.record, limits, rejected=result.rejected,
                            receive_dropped=result.receive_dropped)
    outcome = verdict(measurements, aborted=result.aborted)
    report = build_report(
        options, scenario, deadband, bus_used, controller.description, outcome, measurements,
        result, scheduling, limits, link)
    if hasattr(bus, "fault_counts"):
        report["bus"]["faults"] = bus.fault_counts()
    report["bus"]["opened"] = opened
    if recorder is not None:
        report["files"] = recorder.digests()
        if recorder.write_error is None:
            recorder.write_report(report)
        if recorder.write_error is not None:
            # A run whose files are incomplete cannot pass: hil check would judge other data.
            outcome = Verdict.INCONCLUSIVE if outcome is Verdict.PASS else outcome
            report["verdict"] = outcome.value
    return RunResult(outcome, measurements, report, result, options.out_dir,
                     recorder.write_error if recorder is not None else None)


def _missing_folders(out_dir: Path) -> list[Path]:
    """The folders of ``out_dir`` that do not exist yet, deepest first."""
    out = []
    for folder in (Path(out_dir), *Path(out_dir).parents):
        if folder.exists():
            break
        out.append(folder)
    return out


def _remove_setup_files(recorder: Recorder, created: list[Path]) -> None:
    """Undo what the recorder wrote before the bus failed to open: its empty files, the
    start-of-run report and the folders this run created (never a folder that was there
    before)."""
    for path in (recorder.trace_path, recorder.bus_log_path, recorder.report_path):
        with contextlib.suppress(OSError):
            path.unlink()
    for folder in created:
        with contextlib.suppress(OSError):
            folder.rmdir()


def _loadcell_gap(record) -> dict[str, Any] | None:
    """``timing.loadcell_gap_max_s``'s figures for report.json (None: not measured)."""
    if math.isnan(record.loadcell_gap_max_s):
        return None
    return {"max_s": record.loadcell_gap_max_s, "at_s": record.loadcell_gap_at_s,
            "long": [[t, gap] for t, gap in record.loadcell_gaps]}


def _protocol(options: RunOptions) -> dict[str, Any]:
    """What the bus spoke: the DBC, the mapping and its reply contract."""
    codec = load_codec(options.dbc, options.mapping)
    return {"dbc": str(codec.path), "mapping": str(codec.mapping_path),
            "reply_contract": codec.reply_contract}


@functools.cache
def _versions() -> dict[str, str]:
    # The libraries' own __version__ where they have one: reading four packages' metadata cost
    # each run 6-12 ms (200 ms from a cold disk cache), a tenth of a fast run.
    import can
    import cantools

    out = {"python": platform.python_version()}
    with contextlib.suppress(metadata.PackageNotFoundError):
        out["vbs-hil"] = metadata.version("vbs-hil")
    out.update({"python-can": can.__version__, "cantools": cantools.__version__,
                "numpy": np.__version__})
    return dict(out)


def started_report(
    options: RunOptions, scenario: Scenario, deadband: float, limits: dict[str, float]
) -> dict[str, Any]:
    """The ``report.json`` a run leaves while it runs: what was started, verdict ``incomplete``.

    The run's end replaces it; a folder that still holds it is a run that did not finish.
    """
    return {
        "schema": REPORT_SCHEMA,
        "verdict": "incomplete",
        "aborted": False,
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "started_unix_s": time.time(),  # run time 0 is a moment later (the bus, the stub)
        "why": "written when the run started and replaced when it ends: the run did not "
               "finish (it was killed, or is still running)",
        "scenario": {"name": scenario.name, "description": scenario.description,
                     "plant": scenario.plant, "duration_s": scenario.duration_s},
        "controller": {"kind": options.controller, "deadband_lbf": deadband},
        "bus": {"spec": options.bus, "log": options.bus_log},
        "seed": options.seed,
        "clock": "fast" if options.fast else "realtime",
        "limits": limits,
        "pid": os.getpid(),
    }


def build_report(
    options: RunOptions,
    scenario: Scenario,
    deadband: float,
    bus_used: str,
    controller_description: str,
    outcome: Verdict,
    measurements: list[Measurement],
    result: LoopResult,
    scheduling: list[str],
    limits: dict[str, float],
    link: str | None = None,
) -> dict[str, Any]:
    """The ``report.json`` document (schema in ``docs/report.md``)."""
    record = result.record
    simulated = record.duration_s
    reaction = result.reaction_s
    return {
        "schema": REPORT_SCHEMA,
        "verdict": outcome.value,
        "aborted": result.aborted,
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "scenario": {"name": scenario.name, "description": scenario.description,
                     "plant": scenario.plant, "duration_s": scenario.duration_s},
        "controller": {"kind": options.controller, "description": controller_description,
                       "deadband_lbf": deadband},
        "bus": {"spec": bus_used, "link": link,
                "log": options.bus_log if options.out_dir else None,
                "frames_sent": result.frames_sent,
                "frames_received": result.frames_received,
                "rejected": dict(sorted(result.rejected.items())),
                "late_replies": result.late_replies,
                "own_frames_seen": result.own_frames_seen,
                "watchdog_closes": result.watchdog_closes,
                "loadcells_packed_raw": result.loadcells_packed_raw,
                # Frames the bench's socket dropped unread (None: the bus cannot tell).
                "receive_dropped": result.receive_dropped},
        "protocol": _protocol(options),
        "seed": options.seed,
        "parameters": dict(sorted(options.overrides.items())),
        "clock": "fast" if options.fast else "realtime",
        "controller_latency_s": options.controller_latency_s if options.fast else None,
        "scheduling": scheduling,
        "durations": {"simulated_s": simulated, "wall_s": result.wall_s,
                      "speed_vs_real_time": simulated / result.wall_s if result.wall_s else None},
        "reaction_latency_p99_us": float(reaction.percentile(99) * 1e6)
        if len(reaction) else None,
        "samples": record.samples,
        # What a recorded run needs beyond trace.csv and the bus log to be judged again.
        "record": {
            "clock": record.clock,
            "sample_period_s": record.sample_period_s,
            "duration_s": record.duration_s,
            "initial_cylinder_air_kg": record.initial_cylinder_air_kg,
            "final_cylinder_air_kg": record.final_cylinder_air_kg,
            "initial_buoyancy_lbf": record.initial_buoyancy_lbf,
            "counter_mismatches": record.counter_mismatches,
            # Who sent what (bus.foreign_frames, bus.unsolicited_commands); the events are
            # indices into the valve events the bus log gives back.
            "foreign_frames": dict(sorted((record.foreign_frames or {}).items())),
            "unsolicited_commands": dict(sorted((record.unsolicited_commands or {}).items())),
            "unsolicited_valve_events": [int(i) for i in
                                         np.flatnonzero(record.valve_unsolicited)],
            "limits": limits,
            "watchdog_close_t_s": [float(t) for t in record.watchdog_close_t_s],
            # Wall clock, so the one part of a fast run's record that differs run to run.
            "loadcell_gap": _loadcell_gap(record),
            # Only where the protocol leaves checks unjudged (no echo, no heartbeat).
            **({"not_judged": dict(record.not_judged)} if record.not_judged else {}),
        },
        "controller_failures": [{"t_s": t, "how": how} for t, how in record.controller_failures],
        # The run's faults (hil.faults), as played: kind, window, parameters.
        "faults": [w.as_dict() for w in record.faults],
        "checks": [m.to_dict() for m in measurements],
        "versions": dict(_versions()),
    }
