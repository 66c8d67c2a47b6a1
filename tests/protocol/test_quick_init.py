"""The frames' faster ``__init__`` (hil.protocol.frames._quick_init) keeps what dataclass' own
does, and steps aside for a frame with a ``__post_init__`` (whose checks it would skip)."""

from __future__ import annotations

from dataclasses import dataclass

import pytest

from hil.protocol.frames import LoadCell, _quick_init


def test_a_frame_with_a_post_init_keeps_its_checks():
    @_quick_init
    @dataclass(frozen=True, slots=True)
    class Checked:
        x: float

        def __post_init__(self):
            if self.x < 0:
                raise ValueError("x < 0")

    assert Checked(1.0).x == 1.0
    with pytest.raises(ValueError, match="x < 0"):
        Checked(-1.0)


def test_the_quick_init_builds_the_same_frame():
    frame = LoadCell(12.5, 3)
    assert frame == LoadCell(force_lbf=12.5, counter=3, saturated=False)
    assert type(frame).__init__.__qualname__ == "LoadCell.__init__"
