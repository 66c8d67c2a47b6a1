"""Bus faults over a LoadCell without a counter (docs/faults.md): the counter kinds, and the
copies and swaps whose point is a counter the controller sees repeat, are refused before a bus
opens, one line naming the fault and why (exit 3); the kinds that do apply play as they do
over the bench's own DBC."""

from __future__ import annotations

import csv
import subprocess
import sys

import can
import pytest

from hil.errors import ConfigError
from hil.faults import FaultSchedule, parse_fault
from hil.paths import fixtures_dir
from hil.runner.run import RunOptions, run_bench
from tests.protocol.mappings import FD_MUX, counterless_mapping, own_counter_mapping


@pytest.mark.parametrize(("spec", "why"), [
    ("bus.counter_freeze@10+0.4", "carries no counter .*none to change"),
    ("bus.counter_skip@10+0.4", "carries no counter .*none to change"),
    ("bus.duplicate@10+2", "cannot tell a copied or swapped frame from a new one"),
    ("bus.reorder@10+2:every_n=5", "cannot tell a copied or swapped frame from a new one"),
])
def test_a_fault_with_nothing_to_act_on_is_refused_up_front(tmp_path, spec, why):
    out = tmp_path / "run"
    with pytest.raises(ConfigError, match=why) as error:
        run_bench(RunOptions(duration_s=20, mapping=counterless_mapping(tmp_path), out_dir=out,
                             faults=FaultSchedule((parse_fault(spec),))))
    assert str(error.value).startswith(f"fault {spec.split(':')[0]}")  # the spec as given
    assert "no-counter.toml" in str(error.value)
    assert not out.exists()  # refused before a file was written


def test_a_counter_fault_on_an_own_e2e_counter_is_refused(tmp_path):
    with pytest.raises(ConfigError, match=r"E2E scheme's own .* the bench does not write"):
        run_bench(RunOptions(duration_s=20, fast=False, **own_counter_mapping(tmp_path),
                             faults=FaultSchedule((parse_fault("bus.counter_skip@5+1"),))))


def test_the_cli_refuses_it_in_one_line_exit_3(tmp_path):
    done = subprocess.run(
        [sys.executable, "-m", "hil", "run", "--no-dashboard", "--duration", "20",
         "--mapping", str(counterless_mapping(tmp_path)), "--fault", "bus.counter_skip@10+0.4",
         "--out", str(tmp_path / "run")], capture_output=True, text=True, timeout=120)
    assert done.returncode == 3, done.stdout + done.stderr
    errors = [line for line in done.stderr.splitlines() if "error" in line]
    assert len(errors) == 1 and "Traceback" not in done.stderr
    assert "bus.counter_skip@10+0.4" in errors[0] and "carries no counter" in errors[0]


def test_a_bad_crc_over_a_counterless_loadcell_marks_only_its_window(tmp_path):
    # A well-formed counterless frame is valid: it has no sequence to be out of (the seam took
    # every frame for invalid, so no reply was owed anywhere and the run judged nothing).
    result = run_bench(RunOptions(duration_s=20, mapping=counterless_mapping(tmp_path),
                                  out_dir=tmp_path / "run",
                                  faults=FaultSchedule((parse_fault("bus.bad_crc@10+0.3"),))))
    with open(tmp_path / "run" / "trace.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    bad = [float(r["t_s"]) for r in rows if r["loadcell_sent_ok"] in ("0", "False", "false")]
    assert [round(t, 1) for t in bad] == [10.0, 10.1, 10.2]
    assert result.report["bus"]["faults"] == {"bus.bad_crc": 3}
    assert result.check("timing.missed_replies").value == 0


@pytest.mark.parametrize("max_delta", [1, 2])
def test_a_drop_over_an_own_e2e_counter_owes_what_the_receiver_takes(tmp_path, max_delta):
    # The frame after a lost one steps its E2E counter by 2: a receiver with max_delta_counter
    # 2 takes it (OKSOMELOST) and answers, so the seam must count it valid and await the reply
    # (counted invalid, the answer was unsolicited); with 1 it is rejected and owed nothing.
    opts = own_counter_mapping(tmp_path)
    path = opts["mapping"]
    path.write_text(path.read_text().replace(
        'counter = "Alive",', f'counter = "Alive", max_delta_counter = {max_delta},', 1))
    result = run_bench(RunOptions(duration_s=20, controller="ma", out_dir=tmp_path / "run",
                                  faults=FaultSchedule((parse_fault("bus.drop@5+2:every_n=3"),)),
                                  **opts))
    assert result.report["bus"]["faults"] == {"bus.drop": 6}
    assert result.check("bus.unsolicited_commands").value == 0
    assert result.check("timing.missed_replies").value == 0
    with open(tmp_path / "run" / "trace.csv", newline="") as f:
        invalid = sum(r["loadcell_sent_ok"] in ("0", "False", "false") for r in csv.DictReader(f))
    assert invalid == 6 + (6 if max_delta == 1 else 0)  # the lost, and those after them


@pytest.mark.parametrize("protocol", ["alt", "fd-mux"])
def test_bus_faults_play_on_29_bit_and_can_fd_loadcells(tmp_path, protocol):
    # The seam told the LoadCell by its ID alone and took any extended frame for another: over
    # vbs-alt.dbc (29-bit) and the FD test DBC no bus fault was played, silently. A copy of an
    # FD frame must stay FD, or it is a length error, not a copy.
    opts = ({"dbc": fixtures_dir() / "vbs-alt.dbc", "mapping": fixtures_dir() / "vbs-alt.toml"}
            if protocol == "alt" else FD_MUX)
    result = run_bench(RunOptions(duration_s=20, controller="ma", out_dir=tmp_path / "run",
                                  faults=FaultSchedule((parse_fault("bus.duplicate@5+0.3"),)),
                                  **opts))
    assert result.report["bus"]["faults"] == {"bus.duplicate": 3}
    copies = [m for m in can.LogReader(str(tmp_path / "run" / "bus.blf"))
              if not m.is_rx and 5.0 <= m.timestamp < 5.3 and m.is_extended_id]
    assert len(copies) >= 6 and len({m.is_fd for m in copies}) == 1
    assert result.check("bus.unsolicited_commands").value == 0  # the stub rejects the copies
    assert result.check("timing.missed_replies").value == 0
