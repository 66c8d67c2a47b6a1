"""``hil watch --dbc --mapping``: a bystander decodes a bus that speaks the user's DBC, as the
bench and the stub do (issue 10)."""

from __future__ import annotations

import re
import threading
import uuid

from hil.cli import main
from hil.paths import fixtures_dir
from hil.runner.run import RunOptions, run_bench

ALT = ["--dbc", str(fixtures_dir() / "vbs-alt.dbc"),
       "--mapping", str(fixtures_dir() / "vbs-alt.toml")]


def test_hil_watch_decodes_a_bus_on_the_alt_dbc(capsys):
    channel = f"watch-alt-{uuid.uuid4().hex[:8]}"
    codes = []
    watcher = threading.Thread(target=lambda: codes.append(main(
        ["watch", "--bus", f"virtual:{channel}", "--duration", "3", "--no-dashboard", *ALT])))
    watcher.start()
    try:
        threading.Event().wait(1.0)  # the watcher's bus is open before the run starts
        result = run_bench(RunOptions(controller="kf", bus=f"virtual:{channel}",
                                      deadband_lbf=5.0, duration_s=70.0,  # judged: a step
                                      dbc=fixtures_dir() / "vbs-alt.dbc",
                                      mapping=fixtures_dir() / "vbs-alt.toml"))
    finally:
        watcher.join(timeout=30)
    out = capsys.readouterr().out
    assert result.verdict.value == "pass"
    seen = re.search(r"hil watch: (\d+) frames", out)
    assert seen and int(seen.group(1)) > 1000, out  # 600 LoadCells and their replies
    # Every frame decoded through the alt mapping: none rejected, the replies paired.
    assert "nothing to judge" not in out
    assert re.search(r"bus\.rejected_frames\s+│\s+0 count", out), out
    assert re.search(r"timing\.missed_replies\s+│\s+0 count", out), out
    # A fast run is not paced: seen live, its schedule is the bench's own self-check failing
    # (inconclusive), never a setup error.
    assert codes and codes[0] != 3, out


def test_hil_watch_refuses_a_mapping_that_does_not_fit_its_dbc(capsys):
    code = main(["watch", "--bus", "virtual:x", "--duration", "0.5", "--no-dashboard",
                 "--dbc", str(fixtures_dir() / "vbs-alt.dbc"),
                 "--mapping", str(fixtures_dir() / "vbs.toml")])
    err = capsys.readouterr().err
    assert code == 3
    assert "vbs.toml" in err and "no message 'LoadCell'" in err and "BallastForce" in err
