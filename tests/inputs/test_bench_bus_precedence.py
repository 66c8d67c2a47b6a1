"""Which bus keywords a command opens its bus with: the command line over the bench config, a
spec's own ``@bitrate`` over the file's default for that bus, and the file's ``[bus]`` keywords
(bit rates, FD, ``[bus.options]``) only for the bus the file names. A PCAN adapter's 800 kbit/s
is no bit rate python-can's slcan driver knows, so a file's keywords reaching ``--bus slcan:...``
stop the command instead of opening the adapter asked for."""

from __future__ import annotations

import json
import re
import threading

import can
import pytest

from hil.cli import main
from tests.judged import QUICK_STEP
from tests.pytest_plugin.test_real_board_doc import board  # noqa: F401  (a fixture)

#: A bench file for another adapter: PCAN at a rate slcan does not have, with a driver option.
PCAN_BENCH = ('[bus]\nspec = "pcan:PCAN_USBBUS1"\nbitrate = 800000\ndata_bitrate = 2000000\n'
              '[bus.options]\nf_clock_mhz = 80\n')


@pytest.fixture
def bench(tmp_path, monkeypatch):
    monkeypatch.delenv("VBS_HIL_CONFIG", raising=False)
    monkeypatch.delenv("CAN_INTERFACE", raising=False)
    monkeypatch.delenv("CAN_CHANNEL", raising=False)
    monkeypatch.chdir(tmp_path)
    return tmp_path


def hil(capsys, *argv) -> tuple[int, str, str]:
    """``hil ARGV`` in this process: (exit code, stdout, stderr)."""
    try:
        code = main([str(a) for a in argv])
    except SystemExit as stop:  # argparse's usage errors
        code = stop.code
    captured = capsys.readouterr()
    return int(code), captured.out, captured.err


def settings(capsys, *argv) -> dict:
    code, out, err = hil(capsys, "config", "--json", *argv)
    assert code == 0, err
    return json.loads(out)["settings"]


def test_hil_config_keeps_the_files_keywords_for_its_own_bus_only(bench, capsys):
    (bench / "vbs-hil.toml").write_text(PCAN_BENCH)
    mine = settings(capsys)
    assert mine["bus.bitrate"] == {"value": 800000, "source": "vbs-hil.toml:bus.bitrate"}
    assert mine["bus.options.f_clock_mhz"]["value"] == 80
    other = settings(capsys, "--bus", "slcan:/dev/ttyACM0@500k")
    assert other["bus"] == {"value": "slcan:/dev/ttyACM0@500000", "source": "--bus"}
    assert other["bus.bitrate"] == {"value": 500000, "source": "--bus"}
    for key in ("bus.data_bitrate", "bus.options.f_clock_mhz"):
        assert other[key]["value"] is None, other[key]
        # Shown, with why it does not apply: the user sees the file's value was not lost.
        assert other[key]["source"].startswith(f"not applied: vbs-hil.toml:{key} is for "
                                               "pcan:PCAN_USBBUS1"), other[key]
    # The same adapter named on the command line keeps its keywords.
    same = settings(capsys, "--bus", "pcan:PCAN_USBBUS1")
    assert same["bus.bitrate"]["value"] == 800000
    assert same["bus.options.f_clock_mhz"]["value"] == 80


def test_a_specs_own_bitrate_beats_the_files_for_that_bus(bench, capsys):
    (bench / "vbs-hil.toml").write_text('[bus]\nspec = "slcan:/dev/ttyACM0"\nbitrate = 500000\n'
                                        '[bus.options]\nrtscts = true\n')
    mine = settings(capsys, "--bus", "slcan:/dev/ttyACM0@250k")
    assert mine["bus.bitrate"] == {"value": 250000, "source": "--bus"}
    assert mine["bus.options.rtscts"] == {"value": True,
                                          "source": "vbs-hil.toml:bus.options.rtscts"}
    # A file's own spec@rate is its bit rate for that bus, also when --bus repeats the bus bare.
    (bench / "vbs-hil.toml").write_text('[bus]\nspec = "slcan:/dev/ttyACM0@125k"\n')
    bare = settings(capsys, "--bus", "slcan:/dev/ttyACM0")
    assert bare["bus.bitrate"] == {"value": 125000, "source": "vbs-hil.toml:bus.spec"}


def test_a_file_without_a_bus_keeps_its_keywords_for_python_cans_bus_only(bench, capsys):
    (bench / "vbs-hil.toml").write_text('[bus]\nbitrate = 500000\n')
    assert settings(capsys)["bus.bitrate"]["value"] == 500000
    other = settings(capsys, "--bus", "virtual:x")
    assert other["bus.bitrate"]["value"] is None
    assert "python-can's configured bus" in other["bus.bitrate"]["source"]


def test_hil_run_on_another_bus_gets_none_of_the_files_keywords(bench, capsys):
    pytest.importorskip("serial")
    (bench / "vbs-hil.toml").write_text(PCAN_BENCH)
    # A step that judges the controller, so the run can pass; this is about the bus.
    code, _out, err = hil(capsys, "run", "--no-dashboard", "--bus", "slcan-pty",
                          "--scenario", QUICK_STEP, "--out", bench / "r")
    assert code == 0, err
    opened = json.loads((bench / "r" / "report.json").read_text())["bus"]["opened"]
    assert opened["interface"] == "slcan"
    assert opened["bitrate"] is None and opened["data_bitrate"] is None
    assert "f_clock_mhz" not in opened["options"]


@pytest.mark.wallclock
def test_hil_run_takes_the_specs_bitrate_over_the_files(bench, capsys, board):  # noqa: F811
    (bench / "vbs-hil.toml").write_text(f'[bus]\nspec = "slcan:{board}"\nbitrate = 500000\n')
    code, _out, err = hil(capsys, "run", "--no-dashboard", "--controller", "external",
                          "--realtime", "--bus", f"slcan:{board}@250000", "--duration", "2",
                          "--out", bench / "r")
    assert code in (0, 1, 2), err
    opened = json.loads((bench / "r" / "report.json").read_text())["bus"]["opened"]
    assert opened["bitrate"] == 250000


def test_hil_watch_opens_the_bus_asked_for_with_its_own_bitrate(bench, capsys, board):  # noqa: F811
    (bench / "vbs-hil.toml").write_text(PCAN_BENCH)
    code, out, err = hil(capsys, "watch", "--no-dashboard", "--bus", f"slcan:{board}",
                         "--duration", "1")
    assert code in (0, 1, 2), err  # was exit 3: slcan refused the PCAN file's 800 kbit/s
    assert f"on slcan:{board}" in out and f"on slcan:{board}@" not in out, out
    (bench / "vbs-hil.toml").write_text(f'[bus]\nspec = "slcan:{board}"\nbitrate = 500000\n')
    code, out, err = hil(capsys, "watch", "--no-dashboard", "--bus", f"slcan:{board}@250k",
                         "--duration", "1")
    assert code in (0, 1, 2), err
    # The bit rate the bus was opened with, not the one typed: they agree now.
    assert f"on slcan:{board}@250000" in out, out


def _listen(channel: str, got: list, ready: threading.Event, stop: threading.Event) -> None:
    with can.Bus(interface="virtual", channel=channel) as listener:
        ready.set()
        while True:  # after stop, until the queue is empty: every frame sent is counted
            msg = listener.recv(0.05)
            if msg is not None:
                got.append(msg)
            elif stop.is_set():
                return


def test_hil_replay_plays_onto_the_bench_configs_bus(bench, capsys, good_run):
    channel = f"replay-{bench.name}"
    (bench / "vbs-hil.toml").write_text(f'[bus]\nspec = "virtual:{channel}"\n')
    got: list = []
    ready, stop = threading.Event(), threading.Event()
    thread = threading.Thread(target=_listen, args=(channel, got, ready, stop))
    thread.start()
    try:
        ready.wait(5)
        code, out, err = hil(capsys, "replay", good_run / "bus.blf", "--fast",
                             "--frames", "LoadCell")
    finally:
        stop.set()
        thread.join(5)
    assert code == 0, err
    assert f"onto virtual:{channel}" in out
    sent = int(re.search(r"replayed (\d+) frames", out).group(1))
    assert sent >= 125 and len(got) == sent  # 15 s of LoadCell at 10 Hz, all on the bench's bus


def test_hil_replay_onto_another_bus_gets_none_of_the_files_keywords(bench, capsys, good_run):
    (bench / "vbs-hil.toml").write_text(PCAN_BENCH)
    code, out, err = hil(capsys, "replay", good_run / "bus.blf", "--fast", "--bus",
                         f"virtual:other-{bench.name}")
    assert code == 0, err
    # The bus as opened: no 800 kbit/s, no PCAN option on a bus the file does not name.
    assert f"onto virtual:other-{bench.name}," in out


def test_hil_sweep_takes_only_the_limits_of_a_file_naming_an_adapter(bench, capsys, tmp_path):
    # A sweep runs the stubs in lock-step on no bus at all: the file's PCAN adapter, its bit
    # rates and options are not opened (there is no PCAN here), its limits judge every case.
    (bench / "vbs-hil.toml").write_text(PCAN_BENCH
                                        + '[limits]\n"valves.max_opens_per_min" = 0.5\n')
    _code, _out, err = hil(capsys, "sweep", "--seeds", "1", "--controller", "ma", "--deadband",
                           "5", "--duration", "60", "--workers", "1", "--json",
                           tmp_path / "s.json")
    assert "Traceback" not in err
    sweep = json.loads((tmp_path / "s.json").read_text())
    (case,) = sweep["cases"]
    assert case["verdict"] == "fail", case  # judged by the file's 0.5 opens/min
