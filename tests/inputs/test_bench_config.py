"""The bench config (``vbs-hil.toml`` / ``[tool.vbs-hil]``): found from the working directory
upward, read by ``hil run``/``watch``/``sweep``/``config``, overridden by the command line, and
refused on one line naming the file and the key (issue 10, "The bench PC")."""

from __future__ import annotations

import json
from importlib import metadata

import pytest

from hil.benchconfig import load_bench_config
from hil.paths import fixtures_dir
from tests.inputs.conftest import assert_refused, hil
from tests.judged import QUICK_STEP


@pytest.fixture
def bench(tmp_path, monkeypatch):
    """A bench folder with a subfolder to work in: the config is found upward."""
    monkeypatch.delenv("VBS_HIL_CONFIG", raising=False)
    work = tmp_path / "bench" / "work"
    work.mkdir(parents=True)
    monkeypatch.chdir(work)
    return tmp_path / "bench"


def config_json(capsys, *argv) -> dict:
    from hil.cli import main

    assert main(["config", "--json", *argv]) == 0
    return json.loads(capsys.readouterr().out)


def test_found_upward_with_each_source_named(bench, capsys):
    (bench / "vbs-hil.toml").write_text(
        'controller = "ma"\nclock = "realtime"\nout = "results"\nstub_start_timeout_s = 90\n'
        '[bus]\nspec = "slcan:/dev/ttyACM0"\nbitrate = 500000\n'
        '[bus.options]\nrtscts = true\n'
        '[limits]\n"valves.max_opens_per_min" = 12\n')
    data = config_json(capsys, "--controller", "kf", "--limit", "gas.waste_ratio=3")
    settings = data["settings"]
    assert data["file"] == str(bench / "vbs-hil.toml")
    assert settings["bus"] == {"value": "slcan:/dev/ttyACM0", "source": "vbs-hil.toml:bus.spec"}
    assert settings["bus.bitrate"] == {"value": 500000, "source": "vbs-hil.toml:bus.bitrate"}
    assert settings["bus.options.rtscts"]["source"] == "vbs-hil.toml:bus.options.rtscts"
    assert settings["controller"] == {"value": "kf", "source": "--controller"}
    assert settings["clock"]["source"] == "vbs-hil.toml:clock"
    assert settings["out"]["value"] == str(bench / "results")  # relative to the file
    assert settings["stub_start_timeout_s"]["value"] == 90
    assert settings["limits.valves.max_opens_per_min"]["value"] == 12
    assert settings["limits.gas.waste_ratio"] == {"value": 3.0, "source": "--limit"}
    assert settings["dbc"] == {"value": None, "source": "default"}
    # The plain table says the same, one setting a line.
    from hil.cli import main

    assert main(["config", "--controller", "kf"]) == 0
    text = capsys.readouterr().out
    assert f"bench config: {bench / 'vbs-hil.toml'}" in text
    assert any(line.split() == ["controller", "kf", "--controller"] for line in text.splitlines())


def test_pyproject_table_and_the_environment(bench, capsys, monkeypatch, tmp_path):
    (bench / "pyproject.toml").write_text('[project]\nname = "x"\n[tool.vbs-hil]\n'
                                          'controller = "external"\n')
    assert config_json(capsys)["settings"]["controller"] == {
        "value": "external", "source": "pyproject.toml:tool.vbs-hil.controller"}
    # A nearer pyproject without the table is no bench config: the search goes on upward.
    (bench / "work" / "pyproject.toml").write_text('[project]\nname = "y"\n')
    assert config_json(capsys)["settings"]["controller"]["value"] == "external"
    other = tmp_path / "elsewhere.toml"
    other.write_text('controller = "ma"\n')
    monkeypatch.setenv("VBS_HIL_CONFIG", str(other))
    assert config_json(capsys)["settings"]["controller"]["value"] == "ma"
    monkeypatch.setenv("VBS_HIL_CONFIG", "none")
    assert config_json(capsys)["file"] is None


@pytest.mark.parametrize(("text", "key"), [
    ('controller = "mx"\n', "controller"),
    ('clock = 1\n', "clock"),
    ('colour = "red"\n', "colour"),
    ('[bus]\nspec = "socketcan:can0"\nbitrate = 500000\n', "bus.bitrate"),
    ('[bus]\nspec = "pcan:PCAN_USBBUS1"\nbitrate = "500k"\n', "bus.bitrate"),
    ('[bus]\nspec = "pcan:PCAN_USBBUS1@250k"\nbitrate = 500000\n', "bus.bitrate"),
    ('[bus]\nspec = "no such:bus"\n', "bus.spec"),
    ('[bus]\nfd = "yes"\n', "bus.fd"),
    ('[bus]\nchannel = "can0"\n', "bus.channel"),
    ('[bus.options]\nbitrate = 5\n', "bus.options.bitrate"),
    ('[limits]\nmax_opens_per_min = 5\n', "limits.max_opens_per_min"),
    ('[limits]\n"gas.waste_ratio" = "two"\n', "limits.gas.waste_ratio"),
    ('dbc = "missing.dbc"\n', "dbc"),
    ('stub_start_timeout_s = 0\n', "stub_start_timeout_s"),
    ('controller = \n', "vbs-hil.toml"),  # not TOML at all: the file is named
])
@pytest.mark.parametrize("command", [["config"], ["run", "--no-dashboard"], ["watch"],
                                     ["sweep", "--seeds", "1"]])
def test_a_bad_value_is_one_line_naming_file_and_key(bench, capsys, text, key, command):
    (bench / "vbs-hil.toml").write_text(text)
    code, err = hil(capsys, *command)
    assert_refused(code, err, "vbs-hil.toml", key)
    assert len(err.strip().splitlines()) == 1, err
    assert list((bench / "work").iterdir()) == []  # nothing made (hil run's runs/ folder)


def test_hil_run_takes_controller_out_and_limits_from_it(bench, capsys):
    (bench / "vbs-hil.toml").write_text(
        'controller = "ma"\nout = "results"\n[limits]\n"valves.max_opens_per_min" = 40\n')
    # A step that judges the controller (record.longest_judged_hold_s), so the run can pass.
    code, _err = hil(capsys, "run", "--no-dashboard", "--scenario", QUICK_STEP,
                     "--limit", "gas.waste_ratio=9")
    assert code == 0, _err
    (folder,) = (bench / "results").iterdir()
    assert folder.name.startswith("quick-step-ma-")
    report = json.loads((folder / "report.json").read_text())
    assert report["controller"]["kind"] == "ma"
    assert report["record"]["limits"] == {"valves.max_opens_per_min": 40.0,
                                          "gas.waste_ratio": 9.0}
    opens = next(c for c in report["checks"] if c["name"] == "valves.max_opens_per_min")
    assert opens["limit"] == "<= 40"
    # The command line wins over the file.
    code, _err = hil(capsys, "run", "--no-dashboard", "--duration", "2", "--controller", "kf",
                     "--limit", "valves.max_opens_per_min=30", "--out", bench / "kf")
    report = json.loads((bench / "kf" / "report.json").read_text())
    assert report["controller"]["kind"] == "kf"
    assert report["record"]["limits"]["valves.max_opens_per_min"] == 30.0


def test_hil_run_limit_is_checked_like_watch_and_check(bench, capsys):
    code, err = hil(capsys, "run", "--no-dashboard", "--limit", "valves.max_opens=3")
    assert_refused(code, err, "valves.max_opens")
    code, err = hil(capsys, "run", "--no-dashboard", "--limit", "valves.max_opens_per_min")
    assert code == 3 and "NAME=BOUND" in err
    assert list((bench / "work").iterdir()) == []


# wallclock: a fast run whose controller is a process needs a pass, and the reply latency it is
# judged on is the host's (hil.study.engine.WALL_CLOCK_CHECKS) even on the simulated clock.
@pytest.mark.wallclock
def test_the_bus_as_opened_is_in_the_report(bench, capsys):
    """slcan over the stub's pseudo-terminal, with the bit rate from the bench config: python-
    can's real slcan driver gets it, and report.json says so (not "python-can config")."""
    pytest.importorskip("serial")
    (bench / "vbs-hil.toml").write_text('[bus]\nspec = "slcan-pty"\nbitrate = 500000\n')
    # A step that judges the controller, so the run can pass; this is about the bus.
    code, _err = hil(capsys, "run", "--no-dashboard", "--scenario", QUICK_STEP,
                     "--out", bench / "r")
    assert code == 0, _err
    opened = json.loads((bench / "r" / "report.json").read_text())["bus"]["opened"]
    assert opened["interface"] == "slcan" and opened["channel"].startswith("/dev/pts/")
    assert opened["bitrate"] == 500000


def test_an_external_controller_on_python_cans_config_names_its_bus(monkeypatch, tmp_path):
    """No --bus: python-can's configuration picks the bus; the report names it."""
    import can

    from firmware_stub.node import ControllerNode
    from hil.runner.run import RunOptions, run_bench

    channel = f"cfg-{tmp_path.name}"
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", channel)
    board = can.Bus(interface="virtual", channel=channel)
    node = ControllerNode(board, controller="kf", deadband_lbf=5.0)
    node.start()
    try:
        result = run_bench(RunOptions(controller="external", duration_s=2.0))
    finally:
        node.stop()
        board.shutdown()
    assert result.report["bus"]["spec"] == f"virtual:{channel}"
    assert result.report["bus"]["opened"]["interface"] == "virtual"
    assert result.report["bus"]["opened"]["channel"] == channel


def test_version(capsys):
    from hil.cli import main

    with pytest.raises(SystemExit) as stop:
        main(["--version"])
    assert stop.value.code == 0
    assert capsys.readouterr().out.strip() == f"hil {metadata.version('vbs-hil')}"


def test_defaults_without_a_file(bench):
    config = load_bench_config()
    assert config.path is None and config.value("controller") == "kf"
    assert config.value("stub_start_timeout_s") >= 40  # the guest took 21.8 s under a flood
    assert config.bus_kwargs() == {} and config.limits == {}


def test_hil_watch_takes_its_bus_from_it(bench, capsys):
    (bench / "vbs-hil.toml").write_text(f'[bus]\nspec = "virtual:cfg-{bench.parent.name}"\n')
    from hil.cli import main

    assert main(["watch", "--duration", "0.3", "--no-dashboard"]) == 2  # nothing to judge
    assert f"on virtual:cfg-{bench.parent.name}" in capsys.readouterr().out


def test_a_bench_wide_limit_never_loosens_a_scenarios_own(bench, capsys):
    # The bench config's limits are the bench's defaults: a scenario that asks for a stricter
    # bound is judged by it (a looser file would turn its fail into a pass); --limit still wins.
    scenario = bench / "strict.toml"
    scenario.write_text((fixtures_dir() / "scenarios" / "paper-step.toml").read_text()
                        + '\n[limits]\n"valves.max_opens_per_min" = 0.5\n')
    (bench / "vbs-hil.toml").write_text('[limits]\n"valves.max_opens_per_min" = 20\n'
                                        '"gas.waste_ratio" = 9\n')
    code, _err = hil(capsys, "run", "--no-dashboard", "--scenario", scenario, "--controller",
                     "ma", "--deadband", "5", "--duration", "60", "--out", bench / "a")
    report = json.loads((bench / "a" / "report.json").read_text())
    assert report["record"]["limits"] == {"valves.max_opens_per_min": 0.5,
                                          "gas.waste_ratio": 9.0}
    assert code == 1 and report["verdict"] == "fail"
    code, _err = hil(capsys, "run", "--no-dashboard", "--scenario", scenario, "--controller",
                     "ma", "--deadband", "5", "--duration", "60", "--out", bench / "b",
                     "--limit", "valves.max_opens_per_min=20")
    report = json.loads((bench / "b" / "report.json").read_text())
    assert report["record"]["limits"]["valves.max_opens_per_min"] == 20.0
