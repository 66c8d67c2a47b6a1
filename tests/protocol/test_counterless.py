"""A mapping whose LoadCell has no counter (a legitimate protocol: ``[loadcell]`` without
``counter``, replies by ``any`` or ``event``): what each consumer makes of it.

- the loop pairs the reply by arrival (``any``), as it always did;
- the bus observer (``hil check LOG``, ``hil watch``) judges the log, and says it cannot judge
  ``bus.foreign_frames`` (only a counter tells a second LoadCell sender from the bench);
- the stub accepts every well-formed LoadCell (no sequence to check) and answers it;
- ``echo`` cannot be chosen: it needs a counter to echo (the mapping refuses it).
"""

from __future__ import annotations

import logging
import subprocess
import sys

import pytest

from firmware_stub.controllers import make_estimator
from firmware_stub.node import ControllerLogic
from hil.errors import ConfigError
from hil.observer import observe_log
from hil.paths import dbc_path
from hil.protocol import LoadCell, Setpoint, ValveCmd, load_codec
from hil.runner.run import RunOptions, run_bench
from tests.protocol.mappings import counterless_mapping


@pytest.fixture(scope="module")
def counterless_run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("counterless")
    mapping = counterless_mapping(folder)
    result = run_bench(RunOptions(scenario="paper-step", controller="kf", deadband_lbf=5.0,
                                  duration_s=20, mapping=mapping, out_dir=folder / "run"))
    return mapping, folder / "run", result


def test_the_mapping_has_no_loadcell_counter(counterless_run):
    mapping, _, result = counterless_run
    codec = load_codec(dbc_path(), mapping)
    assert not codec.has(LoadCell, "counter") and not codec.has_counter(LoadCell)
    assert codec.counter_modulus(LoadCell) == 1
    # The loop pairs by arrival: every frame answered, none missed.
    assert result.check("timing.missed_replies").value == 0
    assert result.loop.record.samples == 200


def test_the_observer_judges_a_counterless_bus_log(counterless_run):
    mapping, run, _ = counterless_run
    observer = observe_log(run / "bus.blf", load_codec(dbc_path(), mapping))
    record = observer.record()
    assert record.samples == 200
    assert observer.pairing.answered == 200 and observer.pairing.missed == 0
    assert not record.foreign_frames
    why = record.not_judged["bus.foreign_frames"]
    assert "no counter" in why and "second LoadCell sender" in why


def test_hil_check_on_a_counterless_bus_log_says_what_it_cannot_judge(counterless_run):
    mapping, run, _ = counterless_run
    done = subprocess.run(
        [sys.executable, "-m", "hil", "check", str(run / "bus.blf"), "--mapping", str(mapping)],
        capture_output=True, text=True, timeout=120)
    assert "Traceback" not in done.stderr, done.stderr
    assert done.returncode == 0, done.stdout + done.stderr
    assert "200 samples" in done.stdout
    assert "second LoadCell sender cannot be told" in done.stdout.replace("\n", " ")


def test_the_echo_contract_needs_a_counter(tmp_path):
    text = counterless_mapping(tmp_path).read_text().replace('reply = "any"', 'reply = "echo"')
    path = tmp_path / "echo.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match="needs \\[valve\\] echo_counter"):
        load_codec(dbc_path(), path)


def test_the_stub_accepts_and_answers_every_counterless_loadcell(tmp_path, caplog, capsys):
    codec = load_codec(dbc_path(), counterless_mapping(tmp_path))
    logic = ControllerLogic(make_estimator("ma", dt_s=0.1), deadband_lbf=1.25, codec=codec)
    logic.on_message(codec.encode(Setpoint(30.0, 1.25)), 0.0)
    answers = 0
    with caplog.at_level(logging.DEBUG, logger="firmware_stub.node"):
        for k in range(30):
            # Two identical frames in a row: without a counter, nothing says it is a copy.
            t = 0.1 * k if k < 20 else 3.0 + 0.1 * k  # a silence: the watchdog trips
            logic.on_tick(t)
            out = logic.on_message(codec.encode(LoadCell(30.0, None)), t)
            answers += sum(codec.frame_type(m.arbitration_id) is ValveCmd for m in out)
    stats = logic.stats()
    assert stats.accepted == 30 and answers == 30 and stats.rejected_counter == 0
    assert stats.watchdog_trips == 1
    assert "Logging error" not in capsys.readouterr().err  # the log line took a None counter
