"""The contract's wall-clock times have one home, hil.protocol, and the DBC and docs agree."""

from __future__ import annotations

import inspect
from pathlib import Path

from firmware_stub.node import ControllerLogic, ControllerNode
from hil.protocol import HEARTBEAT_S, WATCHDOG_S

ROOT = Path(__file__).resolve().parents[2]


def test_the_stub_uses_the_protocols_times():
    for cls in (ControllerLogic, ControllerNode):
        params = inspect.signature(cls).parameters
        assert params["watchdog_s"].default == WATCHDOG_S
        assert params["heartbeat_s"].default == HEARTBEAT_S


def test_the_dbc_and_the_docs_state_the_same_times():
    watchdog_ms, heartbeat_ms = round(WATCHDOG_S * 1000), round(HEARTBEAT_S * 1000)
    dbc = (ROOT / "fixtures" / "vbs.dbc").read_text()
    assert f"no valid LoadCell arrived for {watchdog_ms} ms" in dbc
    assert f"every {heartbeat_ms} ms of wall clock while no LoadCell arrives" in dbc
    doc = " ".join((ROOT / "docs" / "protocol.md").read_text().split())
    assert f"{watchdog_ms} ms of wall clock without a valid one" in doc
    assert f"one every {HEARTBEAT_S:g} s of wall clock" in doc
