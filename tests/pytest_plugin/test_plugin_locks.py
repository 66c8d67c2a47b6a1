"""The interface locks on a shared bench PC, and run folders that stay under ``--hil-out``.

The lock folder is shared by every user of the machine, so its files are treated as someone
else's until shown otherwise: a planted link is refused, another user's file is only locked
(never chmodded, truncated or written), and a lock held by another session names its holder and
gives up after the timeout. The tests run as root, as the bench PC's CI does, which is the case
that matters: root may write anything a link points at.
"""

from __future__ import annotations

import os
import stat
import subprocess
import sys
import textwrap
import uuid
from pathlib import Path

import pytest
from conftest import run

from hil.pytest_plugin.locks import (
    InterfaceLock,
    LockError,
    lock_path,
    open_lock_file,
    parse_timeout,
)
from hil.pytest_plugin.session import safe_component
from hil.scenarios import scenarios_dir

pytest_plugins = ["pytester"]

SPEC = "socketcan:can7"
NOBODY = 65534

@pytest.fixture(autouse=True)
def _not_an_xdist_worker(monkeypatch):
    """The holders below stand for another session, not a sibling xdist worker: under
    ``make test``'s xdist pass the worker's variable would add "(xdist worker gwN)" to their
    records."""
    monkeypatch.delenv("PYTEST_XDIST_WORKER", raising=False)


root_only = pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() != 0,
                               reason="needs root to own files as another user")


def _secret(tmp_path: Path) -> Path:
    """A file that stands for a root-only file (/etc/shadow) a planted link points at."""
    target = tmp_path / "root-only" / "shadow"
    target.parent.mkdir()
    target.write_text("root:$6$secret\n")
    target.chmod(0o600)
    return target


def _unchanged(path: Path, text: str, mode: int, uid: int | None = None) -> None:
    info = path.lstat()
    assert path.read_text() == text
    assert stat.S_IMODE(info.st_mode) == mode
    if uid is not None:
        assert info.st_uid == uid


def test_a_planted_symbolic_link_is_refused_and_its_target_untouched(tmp_path):
    target = _secret(tmp_path)
    path = lock_path(SPEC, tmp_path)
    path.symlink_to(target)
    with pytest.raises(LockError, match=r"is a symbolic link to .*shadow: refusing to follow"):
        InterfaceLock(SPEC, tmp_path).acquire()
    _unchanged(target, "root:$6$secret\n", 0o600)
    assert path.is_symlink()


def test_a_dangling_link_is_refused_and_creates_nothing(tmp_path):
    target = tmp_path / "would-be-created"
    lock_path(SPEC, tmp_path).symlink_to(target)
    with pytest.raises(LockError, match="symbolic link"):
        InterfaceLock(SPEC, tmp_path).acquire()
    assert not target.exists()


def test_a_hard_link_to_another_file_is_refused_and_untouched(tmp_path):
    target = _secret(tmp_path)
    os.link(target, lock_path(SPEC, tmp_path))
    with pytest.raises(LockError, match="2 hard links"):
        InterfaceLock(SPEC, tmp_path).acquire()
    _unchanged(target, "root:$6$secret\n", 0o600)


@pytest.mark.parametrize("kind", ["fifo", "folder"])
def test_a_lock_path_that_is_not_a_regular_file_is_refused_without_blocking(tmp_path, kind):
    path = lock_path(SPEC, tmp_path)
    if kind == "fifo":
        os.mkfifo(path)  # opening a FIFO for reading would wait for a writer: it must not
    else:
        path.mkdir()
    with pytest.raises(LockError, match=f"{path.name} is (not a regular file|a folder)"):
        InterfaceLock(SPEC, tmp_path).acquire()


@root_only
def test_another_users_lock_file_is_locked_but_never_chmodded_or_truncated(tmp_path):
    path = lock_path(SPEC, tmp_path)
    record = "user=nobody pid=1 since=2026-01-01T00:00:00Z\n"
    path.write_text(record)
    path.chmod(0o644)
    os.chown(path, NOBODY, NOBODY)
    with InterfaceLock(SPEC, tmp_path) as held:
        _unchanged(path, record, 0o644, NOBODY)
        # Still one interface, still serialised: a second session waits, and is told who
        # holds it although the stale record in the file names someone else.
        with pytest.raises(LockError) as info:
            InterfaceLock(SPEC, tmp_path, timeout_s=0.0).acquire()
        assert f"in use by user root, PID {os.getpid()}, since an unknown time" in str(info.value)
        assert held.path == path
    _unchanged(path, record, 0o644, NOBODY)
    fd, ours = open_lock_file(path)
    os.close(fd)
    assert not ours


def test_own_lock_file_records_its_holder(tmp_path):
    with InterfaceLock(SPEC, tmp_path) as held:
        record = held.path.read_text()
    assert record.startswith("user=") and f" pid={os.getpid()} since=20" in record


HOLDER = """
import sys
from hil.pytest_plugin.locks import InterfaceLock

lock = InterfaceLock(sys.argv[1], sys.argv[2] if len(sys.argv) > 2 else None).acquire()
print("held", flush=True)
sys.stdin.read()  # until the test closes our stdin
"""


class _Holder:
    """A separate process (another session) holding the lock of ``spec``."""

    def __init__(self, spec: str, directory: Path | None = None):
        args = [sys.executable, "-c", HOLDER, spec] + ([str(directory)] if directory else [])
        self.process = subprocess.Popen(args, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                        text=True)
        assert self.process.stdout.readline() == "held\n"

    def __enter__(self) -> subprocess.Popen:
        return self.process

    def __exit__(self, *exc) -> None:
        self.process.stdin.close()
        self.process.wait(timeout=30)


def test_a_held_lock_times_out_naming_its_holder(tmp_path):
    with _Holder(SPEC, tmp_path) as holder:
        with pytest.raises(LockError) as info:
            InterfaceLock(SPEC, tmp_path, timeout_s=0.2).acquire()
        message = str(info.value)
        assert message.startswith(f"{SPEC}: the interface is in use by user ")
        assert f", PID {holder.pid}, since 20" in message
        assert "gave up after" in message and "--hil-lock-timeout" in message
    # Once the holder is gone the kernel has dropped its lock: no stale lock to clean up.
    with InterfaceLock(SPEC, tmp_path, timeout_s=0.0) as lock:
        assert lock.waited_s < 1.0


def test_the_lock_timeout_is_validated():
    assert parse_timeout("0") == 0.0 and parse_timeout("2.5") == 2.5
    for bad in ("-1", "nan", "inf", "soon", ""):
        with pytest.raises(ValueError, match="expected seconds"):
            parse_timeout(bad)


def test_a_session_waiting_too_long_errors_with_one_line_naming_the_holder(pytester):
    spec = f"socketcan:vbs-lock-{uuid.uuid4().hex[:8]}"  # never opened: the lock fails first
    pytester.makepyfile("""
        def test_uses_the_interface(hil_bus):
            pass
    """)
    try:
        with _Holder(spec) as holder:
            result = run(pytester, "--hil-bus", spec, "--hil-lock-timeout", "0.3")
    finally:
        lock_path(spec).unlink(missing_ok=True)
    result.assert_outcomes(errors=1)
    result.stdout.fnmatch_lines([f"{spec}: the interface is in use by user *, "
                                 f"PID {holder.pid}, since *; gave up after *"])
    text = result.stdout.str()
    assert "Traceback" not in text and "locks.py" not in text and "another exception" not in text


def test_a_bad_lock_timeout_stops_the_session(pytester):
    pytester.makepyfile("def test_nothing():\n    pass\n")
    result = run(pytester, "--hil-lock-timeout", "-3")
    assert result.ret == pytest.ExitCode.USAGE_ERROR
    result.stderr.fnmatch_lines(["*--hil-lock-timeout / hil_lock_timeout: got '-3'; expected *"])
    pytester.makeini("[pytest]\nhil_lock_timeout = soon\n")
    result = run(pytester)
    assert result.ret == pytest.ExitCode.USAGE_ERROR
    result.stderr.fnmatch_lines(["*hil_lock_timeout: got 'soon'; expected *"])


# -- run folders ---------------------------------------------------------------------------


def test_safe_component_is_one_name_inside_its_folder():
    assert safe_component("paper-step-kf-5lbf-seed0") == "paper-step-kf-5lbf-seed0"
    for text in ("..", ".", "", "../../x", "a/../..", "..\\..\\x"):
        safe = safe_component(text)
        assert "/" not in safe and "\\" not in safe and safe.strip(".")
        assert Path("out", safe).resolve().parent == Path("out").resolve()


def test_a_scenario_name_cannot_write_outside_hil_out(pytester):
    base = (scenarios_dir() / "paper-step.toml").read_text()
    escape = "../../../../../escaped-" + uuid.uuid4().hex[:8]
    body = base.replace("duration_s = 315.0", "duration_s = 5.0")
    assert body != base
    (pytester.path / "evil.toml").write_text(f"name = {escape!r}\n" + body)
    pytester.makepyfile(textwrap.dedent("""
        def test_run(hil_run):
            hil_run("evil.toml", controller="kf")
    """))
    result = run(pytester, "--hil-out", "out")
    result.assert_outcomes(passed=1)
    out = pytester.path / "out"
    written = [p for p in out.rglob("*escaped-*") if p.is_dir()]
    assert len(written) == 1 and (written[0] / "report.json").is_file()
    assert written[0].parent == out / "test_a_scenario_name_cannot_write_outside_hil_out.py" \
        / "test_run"
    name = escape.rsplit("/", 1)[1]
    for folder in [pytester.path, *pytester.path.parents][:7]:
        assert not list(folder.glob(f"{name}*")), folder
