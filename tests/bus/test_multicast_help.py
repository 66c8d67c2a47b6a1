"""What udp_multicast binds and what TTL it sends with is said where a user looks for it."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("command", ["run", "watch", "replay"])
def test_bus_help_says_what_udp_multicast_binds_and_its_ttl(command):
    result = subprocess.run([sys.executable, "-m", "hil", command, "--help"], capture_output=True,
                            text=True, timeout=60, env={**os.environ, "COLUMNS": "400"})
    assert result.returncode == 0, result.stderr
    text = " ".join(result.stdout.split())
    assert "udp_multicast binds GROUP:43113 (the group address, not 0.0.0.0)" in text
    assert "sends with TTL 0" in text and "hop_limit" in text


def test_protocol_doc_says_the_same():
    text = " ".join((ROOT / "docs" / "protocol.md").read_text().split())
    assert "It binds `GROUP:43113`" in text
    assert "It sends with TTL 0" in text
    assert "hop_limit = 1" in text
