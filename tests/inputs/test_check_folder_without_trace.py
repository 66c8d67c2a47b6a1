"""A run folder whose trace.csv is gone is not judged as a bare bus log by today's bench config:
it would lose the run's own limits, protocol and verdict (an incomplete run's included)."""

from __future__ import annotations

import json
import shutil

from tests.inputs.conftest import assert_refused, hil


def test_a_folder_with_its_report_but_no_trace_is_refused(capsys, tmp_path, good_run):
    folder = tmp_path / "run"
    shutil.copytree(good_run, folder)
    report = json.loads((folder / "report.json").read_text())
    report["verdict"] = "incomplete"  # a killed run's report, say
    (folder / "report.json").write_text(json.dumps(report))
    (folder / "trace.csv").unlink()
    code, err = hil(capsys, "check", folder)
    assert_refused(code, err, str(folder), "trace.csv")
    # Its bus log named on its own is still judged, as a bus log.
    code, err = hil(capsys, "check", folder / "bus.blf")
    assert code in (0, 1, 2) and "Traceback" not in err
