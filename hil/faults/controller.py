"""Faults of the controller seam. (Scaffold: the kinds and their behaviour are being written.)"""

from __future__ import annotations

from hil.faults.catalogue import FaultKind

KINDS: tuple[FaultKind, ...] = ()
