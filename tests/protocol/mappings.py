"""Mappings the protocol tests derive from the fixtures: written into a test's folder."""

from __future__ import annotations

from pathlib import Path

from hil.paths import fixtures_dir

DATA = Path(__file__).parent / "data"
FD_MUX = {"dbc": DATA / "vbs-fd-mux.dbc", "mapping": DATA / "vbs-fd-mux.toml"}


def counterless_mapping(folder: Path, reply: str = "any") -> Path:
    """fixtures/vbs.toml without the LoadCell counter and the echo (so reply = any)."""
    out, table = [], None
    for line in (fixtures_dir() / "vbs.toml").read_text().splitlines():
        if line.startswith("["):
            table = line
        if (table, line.split(" ")[0]) in (("[loadcell]", "counter"),
                                           ("[valve]", "echo_counter")):
            continue
        out.append(line)
    path = folder / "no-counter.toml"
    path.write_text("\n".join(out).replace('reply = "echo"', f'reply = "{reply}"') + "\n")
    return path


def own_counter_mapping(folder: Path) -> dict[str, Path]:
    """tests/protocol/data/vbs-fd-mux.toml with the LoadCell's E2E P01 counter its scheme's own
    (no counter role), as the ValveCmd's E2E P02 counter already is: run options dbc, mapping."""
    text = FD_MUX["mapping"].read_text()
    text = text.replace('counter = "Alive"\nintegrity = { scheme = "e2e-p1", signal = "E2eCrc",',
                        'integrity = { scheme = "e2e-p1", signal = "E2eCrc", counter = "Alive",')
    assert 'counter = "Alive",' in text
    path = folder / "own-counters.toml"
    path.write_text(text)
    return {"dbc": FD_MUX["dbc"], "mapping": path}
