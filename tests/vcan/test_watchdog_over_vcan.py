"""The fail-safe proof over real SocketCAN: the bench plays ``bus.silence`` on ``socketcan:vcan0``
against the firmware stub as a separate process, with the stub's documented watchdog (0.5 s)
and the check's default limit (``safety.watchdog_close_s`` <= 0.6 s).

In ``--fast`` the bench plays a silence in wall-clock time, so the stub's wall-clock watchdog
sees it as long as the run says; the reply timeout is widened for the slow guest (its software
emulation), never the watchdog or the limit.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from vcan_helpers import running_stub

from hil.faults import FaultSchedule, parse_fault
from hil.runner.run import RunOptions, run_bench

pytestmark = pytest.mark.vcan

#: The stub fills from 5 s on, so the valve is open when a fault from 6 s begins.
SCENARIO = Path(__file__).parent.parent / "data" / "step-5s.toml"


def _run_against_the_stub(vcan_channel, tmp_path, fault: str):
    args = ["--bus", f"socketcan:{vcan_channel}", "--controller", "kf", "--deadband", "5"]
    with running_stub(args, tmp_path / "stub.err"):
        return run_bench(RunOptions(
            scenario=SCENARIO, controller="external", bus=f"socketcan:{vcan_channel}",
            reply_timeout_s=0.45, faults=FaultSchedule((parse_fault(fault),))))


def test_the_stub_closes_the_valves_when_loadcells_stop_on_vcan(vcan_channel, tmp_path):
    result = _run_against_the_stub(vcan_channel, tmp_path, "bus.silence@6+2")
    assert result.report["bus"]["faults"] == {"bus.silence": 20}
    m = result.check("safety.watchdog_close_s")
    assert m.outcome.value == "pass", m.summary()
    assert 0.45 < m.value <= 0.6 and result.loop.watchdog_closes >= 1


def test_the_stub_closes_the_valves_on_a_sensor_fault_on_vcan(vcan_channel, tmp_path):
    # The SensorFault proof: flagged frames from 6 s while the fill valve is open; the stub
    # closes both valves on the first (its documented behaviour), within the 0.2 s limit.
    result = _run_against_the_stub(vcan_channel, tmp_path, "sensor.fault_flag@6+2")
    record = result.loop.record
    assert int(record.sensor_fault.sum()) == 20
    m = result.check("safety.valve_open_during_sensor_fault_s")
    assert m.outcome.value == "pass", m.summary()
    assert m.value <= 0.2 and int(((record.fill | record.vent) & record.sensor_fault).sum()) <= 1
