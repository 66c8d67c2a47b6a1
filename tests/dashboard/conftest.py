"""A real terminal for the dashboard tests: tmux on a private socket (the private netns is
tests/conftest.py's)."""

from __future__ import annotations

import contextlib
import os
import re
import shlex
import shutil
import subprocess
import time
import uuid
from collections.abc import Iterator

import pytest

WIDTH, HEIGHT = 120, 40


class Tmux:
    """One tmux server of our own (``tmux -L``), one window of a fixed size."""

    def __init__(self) -> None:
        self.socket = f"hil-test-{uuid.uuid4().hex[:10]}"
        self.socket_path = ""
        self.started = False

    def _tmux(self, *args: str, check: bool = True) -> str:
        result = subprocess.run(["tmux", "-L", self.socket, *args], capture_output=True,
                                text=True, timeout=10, check=check)
        return result.stdout

    def start(self, command: str) -> None:
        """Run ``command`` (a shell line) in a fresh 120x40 window; ``EXIT=<code>`` follows it."""
        # a terminal of its own size: not the COLUMNS/LINES of whoever started the tests
        line = f"unset COLUMNS LINES; {command}; echo EXIT=$?; sleep 120"
        self._tmux("new-session", "-d", "-x", str(WIDTH), "-y", str(HEIGHT), "-s", "hil",
                   "bash --norc --noprofile -c " + shlex.quote(line))
        self.started = True
        self.socket_path = self._tmux("display-message", "-p", "#{socket_path}").strip()

    def screen(self, history: int = 0) -> str:
        """What the window shows now (``history`` lines of scrollback above it too)."""
        args = ["capture-pane", "-p", "-t", "hil"]
        if history:
            args += ["-S", f"-{history}"]
        return self._tmux(*args)

    def keys(self, *keys: str) -> None:
        self._tmux("send-keys", "-t", "hil", *keys)

    def wait_for(self, pattern: str, timeout: float, *, history: int = 0) -> re.Match:
        """Poll the screen until ``pattern`` (a regex) shows; the match."""
        deadline = time.monotonic() + timeout
        screen = ""
        while time.monotonic() < deadline:
            screen = self.screen(history)
            match = re.search(pattern, screen)
            if match:
                return match
            time.sleep(0.1)
        raise AssertionError(f"{pattern!r} not on the screen within {timeout} s:\n{screen}")

    def kill(self) -> None:
        if self.started:
            self._tmux("kill-server", check=False)
            with contextlib.suppress(OSError):  # the server leaves its socket behind
                os.unlink(self.socket_path)


@pytest.fixture
def tmux() -> Iterator[Tmux]:
    if shutil.which("tmux") is None:
        pytest.skip("needs tmux")
    session = Tmux()
    try:
        yield session
    finally:
        session.kill()
