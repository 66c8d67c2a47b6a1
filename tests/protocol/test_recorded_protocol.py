"""A run folder is judged again through the protocol it spoke: when the DBC or mapping its
report.json names is gone, `hil check` says so (it used to fall back to the default DBC, find
none of the run's frames, and pass the valve checks on nothing)."""

from __future__ import annotations

import shutil

from hil.cli import main
from hil.paths import fixtures_dir
from hil.runner.run import RunOptions, run_bench


def test_a_run_whose_mapping_is_gone_is_refused_not_judged_on_the_default_dbc(tmp_path,
                                                                              capsys):
    for name in ("vbs-alt.dbc", "vbs-alt.toml"):
        shutil.copy(fixtures_dir() / name, tmp_path / name)
    # 70 s: past paper-step's first step at 52.5 s by more than the settling limit (judged).
    run_bench(RunOptions(controller="ma", deadband_lbf=5.0, duration_s=70.0,
                         out_dir=tmp_path / "run", dbc=tmp_path / "vbs-alt.dbc",
                         mapping=tmp_path / "vbs-alt.toml"))
    assert main(["check", str(tmp_path / "run")]) in (0, 1)  # judged while the files are there
    capsys.readouterr()
    (tmp_path / "vbs-alt.toml").rename(tmp_path / "moved.toml")
    assert main(["check", str(tmp_path / "run")]) == 3
    err = capsys.readouterr().err
    assert "vbs-alt.toml is no longer there" in err and "--dbc FILE --mapping FILE" in err
    # Given the files, it judges again.
    assert main(["check", str(tmp_path / "run"), "--dbc", str(tmp_path / "vbs-alt.dbc"),
                 "--mapping", str(tmp_path / "moved.toml")]) in (0, 1)
