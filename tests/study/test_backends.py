"""The same study on one process, two local processes and a Dask cluster started from Dask's own
command line on 127.0.0.1: identical per-case results, and a killed worker costs no case."""

from __future__ import annotations

import contextlib
import json
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from hil.study.backends import DaskBackend, InProcessBackend, LocalBackend
from hil.study.engine import make_cases, run_cases
from hil.study.seeds import draws
from hil.study.table import row_result
from hil.study.uncertainty import parse_uncertainty

distributed = pytest.importorskip("distributed", reason="needs the 'cluster' extra")

DASK = Path(sys.executable).with_name("dask")

UNCERTAIN = parse_uncertainty({
    "fill_rate_factor": {"uniform": [0.7, 1.3]},
    "vent_rate_factor": {"normal": [1.0, 0.15], "min": 0.6, "max": 1.4},
    "noise_sigma_lbf": {"uniform": [1.0, 4.0]},
    "controller_latency_ms": {"values": [5.0, 10.0, 40.0]},
})


def _cases(n: int, duration_s: float = 40.0):
    return make_cases(scenario="paper-step", controllers=["ma", "kf"], deadbands_lbf=[2.5],
                      draws=draws(UNCERTAIN, 2026, range(n)), duration_s=duration_s)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class CliCluster:
    """``dask scheduler`` and ``dask worker`` processes, on 127.0.0.1 only."""

    def __init__(self, workers: int):
        port = _free_port()
        self.address = f"tcp://127.0.0.1:{port}"
        self.scheduler = subprocess.Popen(
            [str(DASK), "scheduler", "--host", "127.0.0.1", "--port", str(port),
             "--no-dashboard", "--no-show"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        self.workers: dict[str, subprocess.Popen] = {}
        for _ in range(workers):
            worker_port = _free_port()
            # No nanny: the process we start is the worker, so killing it kills the worker.
            self.workers[f"tcp://127.0.0.1:{worker_port}"] = subprocess.Popen(
                [str(DASK), "worker", self.address, "--host", "127.0.0.1",
                 "--worker-port", str(worker_port), "--nthreads", "1", "--no-nanny",
                 "--no-dashboard", "--death-timeout", "30"],
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        self.client = distributed.Client(self.address, timeout=60, set_as_default=False)
        self.client.wait_for_workers(workers, timeout=60)

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.client.close()
        for proc in (*self.workers.values(), self.scheduler):
            if proc.poll() is None:
                proc.terminate()
        for proc in (*self.workers.values(), self.scheduler):
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


@pytest.fixture(scope="module")
def cluster():
    started = CliCluster(workers=2)
    try:
        yield started
    finally:
        started.close()


@pytest.fixture(scope="module")
def local2():
    with LocalBackend(workers=2) as backend:
        yield backend


@pytest.mark.slow
def test_identical_per_case_results_on_one_process_two_processes_and_dask(cluster, local2):
    cases = _cases(3, duration_s=30.0)
    serial = run_cases(cases, backend=InProcessBackend())
    two = run_cases(cases, backend=local2)
    with DaskBackend(cluster.address) as dask:
        assert dask.workers >= 1
        on_dask = run_cases(cases, backend=dask)
    assert [r.case for r in serial] == cases  # in the order of the cases, whatever finished first
    verdicts = {r.verdict for r in serial}
    assert len({r.case.parameters["fill_rate_factor"] for r in serial}) == 3  # really sampled
    assert verdicts <= {"pass", "fail", "inconclusive"}
    for a, b, c in zip(serial, two, on_dask, strict=True):
        assert a.same_outcome(b), _difference(a, b)
        assert a.same_outcome(c), _difference(a, c)


def _difference(a, b) -> str:
    values = {k: (a.values.get(k), b.values.get(k)) for k in a.values
              if a.values.get(k) != b.values.get(k)}
    return (f"{a.case.key}: {a.verdict} vs {b.verdict}, failed {a.failed} vs {b.failed}, "
            f"values {values}")


# wallclock: the re-runs are compared on verdict and failed checks, which take in the stub's
# reply latency as this host delivered it (hil.study.engine.WALL_CLOCK_CHECKS) even on the
# simulated clock: beside an xdist worker a case failed timing.response_latency_p99_ms in one run
# and passed in the other.
@pytest.mark.wallclock
@pytest.mark.slow
def test_a_dask_worker_killed_mid_study_costs_no_case(cluster, tmp_path):
    from hil.runner.sweep import run_sweep

    # A third worker, the one this test kills, while it runs a case.
    extra_port = _free_port()
    extra_address = f"tcp://127.0.0.1:{extra_port}"
    extra = subprocess.Popen(
        [str(DASK), "worker", cluster.address, "--host", "127.0.0.1", "--worker-port",
         str(extra_port), "--nthreads", "1", "--no-nanny", "--no-dashboard"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    cluster.workers[extra_address] = extra
    cluster.client.wait_for_workers(3, timeout=60)
    killed: list[tuple[int, int]] = []  # (cases finished, cases the victim was running)
    seen = []

    def on_result(result) -> None:
        seen.append(result.case.key)
        if killed:
            return
        running = cluster.client.processing().get(extra_address, ())
        if running:
            extra.send_signal(signal.SIGKILL)
            extra.wait()
            killed.append((len(seen), len(running)))

    table = tmp_path / "study.table.jsonl"
    with DaskBackend(cluster.address) as dask:
        sweep = run_sweep(["ma", "kf"], [1.25], 8, duration_s=20.0, root_seed=7,
                          uncertainty=UNCERTAIN, backend=dask, table=str(table),
                          on_result=on_result)
    assert killed, "the extra worker never ran a case: nothing was killed"
    finished_before, running = killed[0]
    assert finished_before < 16 and running >= 1
    assert sweep["complete"] and sweep["cases_finished"] == sweep["cases_total"] == 16
    keys = [c["key"] for c in sweep["cases"]]
    assert sorted(keys) == sorted(set(keys)) and len(seen) == len(set(seen)) == 16
    lines = table.read_text().splitlines()[1:]
    assert len(lines) == 16  # each case once in the streamed table too
    assert all(c["verdict"] in ("pass", "fail", "inconclusive") for c in sweep["cases"])
    # The cases the dead worker held ran again elsewhere and gave what one process gives.
    again = run_cases([c for c in _sweep_cases(sweep)], backend=InProcessBackend())
    by_key = {c["key"]: c for c in sweep["cases"]}
    for result in again:
        row = by_key[result.case.key]
        assert (row["verdict"], tuple(row["failed"])) == (result.verdict, result.failed)


def _sweep_cases(sweep):
    return [row_result(c).case for c in sweep["cases"][::5]]


def test_a_bad_dask_address_is_one_line_naming_the_option():
    from hil.errors import ConfigError
    from hil.study.backends import parse_dask_spec

    assert parse_dask_spec("local") == ("local", None)
    assert parse_dask_spec("local:3") == ("local", 3)
    assert parse_dask_spec("tcp://127.0.0.1:8786") == ("address", None)
    for bad in ("local:0", "local:x", "127.0.0.1:8786", "http://h:1", "tcp://h"):
        with pytest.raises(ConfigError, match="--dask"):
            parse_dask_spec(bad)
    with pytest.raises(ConfigError, match="cannot reach a Dask scheduler"):
        DaskBackend(f"tcp://127.0.0.1:{_free_port()}", connect_timeout_s=1.0)


def test_stop_ends_a_local_study_promptly_and_keeps_only_finished_cases(local2):
    cases = _cases(40, duration_s=120.0)
    stop = threading.Event()
    got = []

    def on_result(result) -> None:
        got.append(result)
        if len(got) == 3:
            stop.set()

    start = time.perf_counter()
    results = run_cases(cases, backend=local2, on_result=on_result, stop=stop)
    took = time.perf_counter() - start
    # The backend's workers outlive a batch (and a stop): the next one runs on them.
    again = run_cases(cases[:2], backend=local2)
    # Nothing after the stop is reported: the cases running then were cut short, not kept.
    assert len(results) == 3 and results == sorted(results, key=lambda r: cases.index(r.case))
    assert all(r.verdict != "aborted" for r in results)
    assert len(again) == 2 and [r.case for r in again] == cases[:2]
    # 37 cases of 120 s were left: far more than the stop took (an order of magnitude apart).
    assert took < 37 * min(r.wall_s for r in results) / 2 + 5




@pytest.mark.slow
def test_hil_sweep_dask_address_runs_the_study_on_the_cluster(cluster, tmp_path, capsys):
    from hil.cli import main

    out = tmp_path / "sweep.json"
    code = main(["sweep", "--controller", "kf", "--deadband", "2.5", "--seeds", "3",
                 "--duration", "70", "--root-seed", "3", "--dask", cluster.address,
                 "--json", str(out)])
    assert code == 0, capsys.readouterr().err
    sweep = json.loads(out.read_text())
    assert sweep["backend"] == f"dask {cluster.address}" and sweep["complete"]
    here = run_cases([row_result(c).case for c in sweep["cases"]], backend=InProcessBackend())
    assert [r.verdict for r in here] == [c["verdict"] for c in sweep["cases"]]
