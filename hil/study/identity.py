"""What decides a study's results beyond its settings: the content of the files it reads.

A results table (:mod:`hil.study.table`) is resumed only by the same study. The scenario's
name alone does not say that: the file behind it (setpoints, duration, limits, faults), the
plant profile it names, the DBC and the mapping can all change between two runs of one
command line, and a table resumed across such a change would judge one verdict on rows of
two studies. :func:`study_inputs` gives each file's SHA-256 and the versions of the code that
turns them into a result, for the table's header.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any


def _sha256(path: Path) -> str:
    from hil.runner.recorder import file_digest

    return file_digest(path)["sha256"]


def study_inputs(scenario: str | Path) -> dict[str, Any]:
    """``{"files": {role: {"path", "sha256"}}, "versions": {...}}`` for a study of
    ``scenario`` (a name or a path), run on the default DBC and mapping as every case is.

    Raises:
        ConfigError: for a scenario or plant profile that does not exist.
    """
    from hil.paths import dbc_path, mapping_path
    from hil.plant.profile import plant_profile_path
    from hil.scenarios import load_scenario, scenario_path

    paths = {"scenario file": scenario_path(scenario),
             "plant profile": plant_profile_path(load_scenario(scenario).plant),
             "DBC": dbc_path(), "mapping": mapping_path()}
    return {"files": {role: {"path": str(path), "sha256": _sha256(path)}
                      for role, path in paths.items()},
            "versions": _versions()}


@functools.cache
def _versions() -> dict[str, str]:
    # What turns the files into a result: the bench (and its stub controllers) and the
    # random generators' numpy; a resumed table run by other code is another study.
    import numpy as np

    import hil

    return {"vbs-hil": hil.__version__, "code": _code_digest(), "numpy": np.__version__}


def _code_digest() -> str:
    """SHA-256 of the bench's and the stub's Python sources: the version number stays the same
    from commit to commit while what judges a case does not."""
    import hashlib
    from pathlib import Path

    import firmware_stub
    import hil

    digest = hashlib.sha256()
    for package in (hil, firmware_stub):
        root = Path(package.__file__).resolve().parent
        for path in sorted(root.rglob("*.py")):
            digest.update(str(path.relative_to(root.parent)).encode() + b"\0")
            digest.update(path.read_bytes())
    return digest.hexdigest()


def difference(theirs: dict[str, Any], ours: dict[str, Any]) -> str | None:
    """What differs between two studies' identities, in words, or None if nothing does.

    Files are compared by content (a moved plant profile with the same bytes is the same
    study; the scenario's own name or path is compared as given).
    """
    for key in sorted(set(theirs) | set(ours)):
        mine, other = ours.get(key), theirs.get(key)
        if key == "files":
            if not isinstance(other, dict):
                return ("the table records no file digests (written by an older vbs-hil), so "
                        "its scenario, plant, DBC and mapping cannot be shown to be these")
            for role in sorted(set(other) | set(mine or {})):
                was, now = other.get(role) or {}, (mine or {}).get(role) or {}
                if was.get("sha256") != now.get("sha256"):
                    return (f"the {role} {now.get('path') or was.get('path')} changed: SHA-256 "
                            f"{str(was.get('sha256'))[:12]}… there, "
                            f"{str(now.get('sha256'))[:12]}… now")
            continue
        if isinstance(mine, dict) and isinstance(other, dict) and key == "versions":
            for name in sorted(set(other) | set(mine)):
                if other.get(name) != mine.get(name):
                    return (f"{key}.{name}: {other.get(name)!r} there, "
                            f"{mine.get(name)!r} now")
            continue
        if other != mine:
            return f"{key}: {other!r} there, {mine!r} now"
    return None
