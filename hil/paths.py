"""Where the bench finds the files it ships: the DBC, plant profiles and scenarios."""

from __future__ import annotations

from pathlib import Path

_PACKAGE_DIR = Path(__file__).resolve().parent


def fixtures_dir() -> Path:
    """The ``fixtures/`` folder: the repository's in a checkout, the packaged copy in a wheel."""
    for candidate in (_PACKAGE_DIR.parent / "fixtures", _PACKAGE_DIR / "fixtures"):
        if candidate.is_dir():
            return candidate
    raise FileNotFoundError(f"no fixtures folder next to {_PACKAGE_DIR}")


def dbc_path() -> Path:
    """The single source of truth for the bus: ``fixtures/vbs.dbc``."""
    return fixtures_dir() / "vbs.dbc"


def mapping_path() -> Path:
    """The default mapping of the bench's roles onto :func:`dbc_path`: ``fixtures/vbs.toml``."""
    return fixtures_dir() / "vbs.toml"
