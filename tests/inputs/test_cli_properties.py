"""Property tests over the command line's argv and over TOML files: whatever a user types, the
CLI ends with an exit code it documents (0, 1, 2, 3, 130), never a traceback, and writes nothing
outside the output folder it was given.

Bounded and derandomized (the same examples on every machine, no deadline), so CI cannot flake
on them; the runs they start are short (--duration at most 0.5 s simulated)."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import hil.report
from hil.cli import main
from hil.config import ConfigError
from hil.plant.profile import load_plant_profile
from hil.scenarios import load_scenario

EXITS = {0, 1, 2, 3, 130}
OUTSIDE = f"/tmp/vbs-hil-prop-{os.getpid()}.blf"  # a --bus-log that would escape --out
PROPERTY = settings(derandomize=True, max_examples=30, deadline=None, database=None,
                    suppress_health_check=list(HealthCheck))

NUMBERS = ["0", "-1", "0.05", "0.3", "1", "5", "101", "1e308", "-1e308", "nan", "inf", "1e-300",
           "x", "", "0x10", str(2**70)]


@pytest.fixture(scope="module")
def inputs(tmp_path_factory, good_run):
    root = tmp_path_factory.mktemp("inputs")
    os.mkfifo(root / "fifo.toml")
    (root / "folder").mkdir()
    (root / "latin1.toml").write_bytes(b"name = '\xfc'\n")
    (root / "ok.toml").write_text("duration_s = 0.4\n")
    return {"paths": [str(root / "fifo.toml"), str(root / "folder"), str(root / "latin1.toml"),
                      str(root / "ok.toml"), "/dev/zero", str(root / "missing.toml"),
                      str(good_run), str(good_run / "bus.blf"), str(good_run / "trace.csv"),
                      str(good_run / "report.json"), "paper-step", "paper", "field"]}


def _argv(draw, paths: list[str]) -> list[str]:
    command = draw(st.sampled_from(["run", "check", "replay", "report", "nosuch"]))
    path = st.sampled_from(paths)
    number = st.sampled_from(NUMBERS)
    if command == "run":
        options = {
            "--scenario": path, "--plant": path, "--deadband": number,
            "--latency-ms": number, "--seed": number,
            "--bus": st.sampled_from(["virtual:prop", "virtual:prop@500k", "nosuch:x", ":",
                                      "slcan:/dev/ttyPROP0", "udp_multicast:x@1M"]),
            "--bus-log": st.sampled_from(["bus.blf", "bus.asc", "bus.mf4", "../x.blf",
                                          OUTSIDE, "bus", ""]),
            "--controller": st.sampled_from(["kf", "ma", "external", "x"]),
            "--realtime": st.none(), "--bogus": st.none(),
        }
        argv = ["run", "--no-dashboard",
                "--duration", draw(st.sampled_from(["0.05", "0.3", "0.5", "0", "-1", "nan"]))]
    elif command == "check":
        options = {"--limit": st.sampled_from(["valves.max_opens_per_min=3", "x=1", "nope",
                                               "valves.max_opens_per_min=nan"])}
        argv = ["check", draw(path)]
    elif command == "replay":
        options = {"--skip": number, "--gap": number, "--frames": st.sampled_from(
            ["LoadCell", "NoSuch", ",", "0x100"]), "--realtime": st.none(), "--fast": st.none()}
        argv = ["replay", draw(path), "--bus", "virtual:prop", "--fast"]
    elif command == "report":
        options = {}
        argv = ["report", draw(path)]
    else:
        return ["nosuch", draw(path)]
    chosen = draw(st.lists(st.sampled_from(sorted(options)), max_size=3, unique=True)) \
        if options else []
    for name in chosen:
        value = draw(options[name])
        argv += [name] if value is None else [name, value]
    return argv


@st.composite
def argvs(draw, paths):
    return _argv(draw, paths)


def _run_in(folder: Path, argv: list[str], capsys) -> tuple[int, str]:
    cwd = os.getcwd()
    os.chdir(folder)
    try:
        try:
            code = main(argv)
        except SystemExit as stop:
            code = stop.code if isinstance(stop.code, int) else 3
    finally:
        os.chdir(cwd)
    return code, capsys.readouterr().err


def _snapshot(root: Path) -> set[str]:
    return {str(p) for p in root.rglob("*")}


def test_any_argv_ends_in_a_documented_exit_and_writes_only_under_out(inputs, capsys,
                                                                       monkeypatch):
    # The HTML report after a run is tested elsewhere; here it only costs time.
    monkeypatch.setattr(hil.report, "report_after_run", lambda *a, **k: None)
    watched = [Path(p) for p in inputs["paths"] if Path(p).is_absolute()]
    watched_dirs = {p.parent for p in watched} - {Path("/dev")}
    before = {d: _snapshot(d) for d in watched_dirs}

    @PROPERTY
    @given(argv=argvs(inputs["paths"]))
    def check(argv):
        work = Path(tempfile.mkdtemp(prefix="prop-"))
        try:
            out = work / "out"
            full = [*argv, "--out", str(out)] if argv[0] in ("run", "report") else argv
            if argv[0] == "report":
                full = [*argv, "--out", str(out / "r.html")]
            code, err = _run_in(work, full, capsys)
            assert code in EXITS, (full, code, err)
            assert "Traceback" not in err, (full, err)
            if code == 3 and argv[0] == "run":
                assert not out.exists(), (full, "a refused run left files")
            outside = {p for p in _snapshot(work) if not p.startswith(str(out))}
            assert not outside, (full, outside)
            assert not Path(OUTSIDE).exists(), full
            for d in watched_dirs:
                assert _snapshot(d) == before[d], (full, _snapshot(d) ^ before[d])
        finally:
            shutil.rmtree(work, ignore_errors=True)

    check()


VALUES = st.one_of(
    st.sampled_from([0, -1, 1, 0.05, 101, 1e308, -1e308, float("nan"), float("inf"), 1e-300,
                     2**70, True, "x", "", "paper", [], [1], [[0, 1]], [[0, 1e308]],
                     [[1e308, 1]], {}, {"a": 1}]),
    st.floats(allow_nan=True, allow_infinity=True),
)
SCENARIO_KEYS = ["duration_s", "deadband_lbf", "plant", "name", "setpoint.low_lbf",
                 "setpoint.high_lbf", "setpoint.period_s", "setpoint.kind", "setpoint.steps",
                 "disturbances.depth_profile_m", "disturbances.payload_changes_lbf",
                 "limits.valves.max_opens_per_min", "nosuch"]
PLANT_KEYS = ["vehicle.wet_weight_lbf", "environment.depth_m", "chamber.volume_max_l",
              "chamber.initial_volume_l", "cylinder.initial_pressure_bar", "fill.model",
              "fill.rate_lbf_per_s", "vent.rate_lbf_per_s", "loadcell.sample_rate_hz",
              "loadcell.range_max_lbf", "loadcell.noise.model", "loadcell.noise.tones",
              "loadcell.noise.sigma_lbf", "integration.max_step_s", "nosuch.x"]


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return {"nan": "nan", "inf": "inf", "-inf": "-inf"}.get(repr(value), repr(value))
    if isinstance(value, str):
        return repr(value).replace("'", '"') if "'" not in value else '"x"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + "}"
    return str(value)


def _toml(pairs: dict[str, object]) -> str:
    tables: dict[str, list[str]] = {}
    for key, value in pairs.items():
        table, _, name = key.rpartition(".") if key.count(".") and not key.startswith(
            "limits.") else ("", "", key)
        if key.startswith("limits."):
            table, name = "limits", f'"{key[len("limits."):]}"'
        tables.setdefault(table, []).append(f"{name} = {_toml_value(value)}")
    text = "\n".join(tables.pop("", []))
    for table, lines in tables.items():
        text += f"\n[{table}]\n" + "\n".join(lines)
    return text + "\n"


@PROPERTY
@given(pairs=st.dictionaries(st.sampled_from(SCENARIO_KEYS + [f"plant:{k}" for k in PLANT_KEYS]),
                             VALUES, min_size=1, max_size=4))
def test_any_toml_is_loaded_or_refused_with_a_config_error(pairs):
    scenario = {k: v for k, v in pairs.items() if not k.startswith("plant:")}
    plant = {k[len("plant:"):]: v for k, v in pairs.items() if k.startswith("plant:")}
    with tempfile.TemporaryDirectory() as folder:
        for loader, table, name in ((load_scenario, scenario, "s.toml"),
                                    (load_plant_profile, plant, "p.toml")):
            if not table:
                continue
            path = Path(folder) / name
            path.write_text(_toml(table))
            try:
                loader(path)
            except ConfigError as error:
                assert str(path) in str(error)  # names the file


@PROPERTY
@given(pairs=st.dictionaries(st.sampled_from(SCENARIO_KEYS), VALUES, min_size=1, max_size=3))
def test_any_scenario_through_the_cli(pairs, capsys):
    hil.report.report_after_run = _no_report
    work = Path(tempfile.mkdtemp(prefix="prop-toml-"))
    try:
        (work / "s.toml").write_text(_toml(pairs))
        out = work / "out"
        code, err = _run_in(work, ["run", "--scenario", "s.toml", "--duration", "0.5",
                                   "--no-dashboard", "--out", str(out)], capsys)
        assert code in EXITS and "Traceback" not in err, (pairs, code, err)
        if code == 3:
            assert not out.exists(), (pairs, err)  # a refused run writes nothing
        assert {p.name for p in work.iterdir()} <= {"s.toml", "out"}
    finally:
        shutil.rmtree(work, ignore_errors=True)
        hil.report.report_after_run = _real_report


_real_report = hil.report.report_after_run


def _no_report(*args, **kwargs) -> None:
    return None
