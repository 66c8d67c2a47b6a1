"""The bench and the firmware stub speaking the deliberately different DBC
(``fixtures/vbs-alt.dbc``: 29-bit IDs, Motorola signals in newtons, an enum valve command, a
CRC-16 over the ID and the data) over real SocketCAN, the stub a separate process: the paper's
step, judged on the true force, passes as it does over the shipped DBC."""

from __future__ import annotations

import pytest
from vcan_helpers import running_stub

from hil.paths import fixtures_dir
from hil.runner.run import RunOptions, run_bench

pytestmark = pytest.mark.vcan


@pytest.mark.parametrize("deadband_lbf", [5.0, 1.25])
def test_the_papers_step_passes_over_the_alt_dbc_on_vcan(vcan_channel, tmp_path, deadband_lbf):
    dbc, mapping = fixtures_dir() / "vbs-alt.dbc", fixtures_dir() / "vbs-alt.toml"
    args = ["--bus", f"socketcan:{vcan_channel}", "--controller", "kf",
            "--deadband", f"{deadband_lbf:g}", "--dbc", str(dbc), "--mapping", str(mapping)]
    with running_stub(args, tmp_path / "stub.err"):
        # The first 120 s of the paper's step (two holds and a change), in simulated time; the
        # reply timeout is widened for the slow guest, never a limit.
        result = run_bench(RunOptions(
            scenario="paper-step", controller="external", bus=f"socketcan:{vcan_channel}",
            deadband_lbf=deadband_lbf, duration_s=120.0, reply_timeout_s=0.45,
            dbc=dbc, mapping=mapping))
    assert result.report["protocol"]["dbc"].endswith("vbs-alt.dbc")
    assert result.loop.frames_received > 1000  # the stub's replies really came over vcan
    assert result.verdict.value == "pass", [m.summary() for m in result.failures()]
