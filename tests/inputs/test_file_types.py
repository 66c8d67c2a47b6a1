"""Every file a user names goes through hil.files: a folder, FIFO, device, symlink loop,
unreadable or not-UTF-8 file is a one-line error naming it (exit 3), never a hang, a
MemoryError or a traceback."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from hil.errors import ConfigError
from hil.files import check_regular_file, read_text
from tests.inputs.conftest import assert_refused, hil, hil_process


@pytest.fixture
def bad_paths(tmp_path) -> dict[str, Path]:
    (tmp_path / "folder.toml").mkdir()
    os.mkfifo(tmp_path / "fifo.toml")
    os.symlink(tmp_path / "b.toml", tmp_path / "a.toml")
    os.symlink(tmp_path / "a.toml", tmp_path / "b.toml")
    (tmp_path / "latin1.toml").write_bytes("name = 'Gr\xfcn'\n".encode("latin-1"))
    return {"folder": tmp_path / "folder.toml", "FIFO": tmp_path / "fifo.toml",
            "character device": Path("/dev/zero"), "symlink loop": tmp_path / "a.toml",
            "not UTF-8": tmp_path / "latin1.toml",
            "unreadable": Path("/proc/self/mem")}  # a regular file whose read fails (EIO)


EXPECTED = {"folder": "is a folder", "FIFO": "is a FIFO", "character device":
            "is a character device", "symlink loop": "symlink loop",
            "not UTF-8": "is not UTF-8", "unreadable": "cannot be read"}


@pytest.mark.parametrize("kind", list(EXPECTED))
def test_read_text_refuses_what_is_no_regular_text_file(bad_paths, kind):
    with pytest.raises(ConfigError, match=EXPECTED[kind]) as info:
        read_text(bad_paths[kind], "a scenario (.toml)")
    assert str(bad_paths[kind]) in str(info.value)
    assert "expected a scenario (.toml)" in str(info.value)


def test_reads_are_capped(tmp_path):
    big = tmp_path / "big.toml"
    big.write_bytes(b"#" * 2000)
    with pytest.raises(ConfigError, match="at most"):
        read_text(big, "a scenario", max_bytes=1000)
    assert read_text(big, "a scenario", max_bytes=2000) == "#" * 2000


def test_unreadable_without_root(tmp_path):
    secret = tmp_path / "secret.toml"
    secret.write_text("name = 'x'\n")
    secret.chmod(0)
    if os.access(secret, os.R_OK):
        # root reads anything: run the check as nobody
        pid = os.fork()
        if pid == 0:  # pragma: no cover - child
            try:
                os.setuid(65534)
                try:
                    check_regular_file(secret, "a scenario")
                except ConfigError as error:
                    os._exit(0 if "permission denied" in str(error).lower() else 2)
                os._exit(1)
            except BaseException:
                os._exit(3)
        _, status = os.waitpid(pid, 0)
        code = os.waitstatus_to_exitcode(status)
        if code == 3:
            pytest.skip("cannot drop to uid 65534 here")
        assert code == 0
    else:
        with pytest.raises(ConfigError, match="permission denied"):
            check_regular_file(secret, "a scenario")


@pytest.mark.parametrize("kind", list(EXPECTED))
@pytest.mark.parametrize("use", ["scenario", "plant", "check", "replay", "report"])
def test_cli_refuses_bad_paths_in_one_line(bad_paths, capsys, tmp_path, monkeypatch, kind, use):
    monkeypatch.chdir(tmp_path)
    path = str(bad_paths[kind])
    argv = {"scenario": ["run", "--scenario", path, "--no-dashboard"],
            "plant": ["run", "--plant", path, "--duration", "1", "--no-dashboard"],
            "check": ["check", path], "replay": ["replay", path, "--bus", "virtual:bad-input"],
            "report": ["report", path]}[use]
    if kind == "folder" and use in ("check", "report"):
        argv = [argv[0], path]  # an empty folder is no run folder
    before = set(tmp_path.iterdir())
    code, err = hil(capsys, *argv)
    assert_refused(code, err, path)
    assert set(tmp_path.iterdir()) == before  # no runs/ folder


def test_fifo_and_dev_zero_never_block_or_exhaust_memory(tmp_path):
    """As a separate process with a timeout: a FIFO nobody writes would block open() forever,
    /dev/zero would read until MemoryError."""
    os.mkfifo(tmp_path / "fifo.toml")
    for argv in (["run", "--scenario", tmp_path / "fifo.toml"], ["check", "/dev/zero"],
                 ["run", "--plant", "/dev/zero"]):
        proc = hil_process(*argv, cwd=tmp_path, timeout=30)
        assert proc.returncode == 3, proc.stderr
        assert "Traceback" not in proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
