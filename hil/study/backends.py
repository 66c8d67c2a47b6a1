"""Where a study's cases run: this process, local worker processes, or a Dask cluster.

Every backend has ``run(cases, stop) -> Iterator[(position, CaseResult)]``, yielding each case as
it finishes, and ``close()``; each is a context manager and may run many batches before it is
closed (its workers stay up). Which backend runs a case changes nothing in its result: a case
is plain data and :func:`hil.study.engine.execute_case` a function of it alone.

- :class:`InProcessBackend`: one case after the other, here (``--workers 1``).
- :class:`LocalBackend`: a pool of worker processes, one pinned to each core (the default).
- :class:`DaskBackend`: a Dask distributed scheduler (``tcp://host:8786``) or a
  ``LocalCluster`` it starts (``local[:N]``), from the optional ``cluster`` extra. Dask moves
  the cases of a worker that dies to the others; the engine keeps the first answer per case.

:func:`open_backend` picks one from the command line's ``--dask`` and ``--workers``.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import threading
import time
import uuid
from collections.abc import Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Any

from hil.errors import ConfigError
from hil.study.engine import CaseResult, StudyCase, execute_case

#: How often a backend waiting for results looks at ``stop``.
POLL_S = 0.1


class _Backend:
    name = "backend"
    workers = 1

    def __enter__(self):
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Stop the workers (a backend that started none has nothing to do)."""

    def describe(self) -> str:
        return f"{self.name}, {self.workers} worker(s)"


class InProcessBackend(_Backend):
    """Run each case here, in turn; ``stop`` ends the running case at its next sample."""

    name = "in-process"

    def run(self, cases: Sequence[StudyCase],
            stop: threading.Event) -> Iterator[tuple[int, CaseResult]]:
        for position, case in enumerate(cases):
            if stop.is_set():
                return
            yield position, execute_case(case, stop)


# -- local processes --------------------------------------------------------------------------

#: A worker process's stop flag (a multiprocessing Event), set by the pool's initializer.
_WORKER_STOP: Any = None


def _init_worker(counter: Any, stop: Any) -> None:
    """Each worker: its own core in turn, Ctrl-C left to the parent, the shared stop flag."""
    global _WORKER_STOP
    _WORKER_STOP = stop
    # The terminal sends SIGINT to the whole process group; the parent decides what stops.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if not hasattr(os, "sched_setaffinity"):
        return
    cpus = sorted(os.sched_getaffinity(0))
    with counter.get_lock():
        index = counter.value
        counter.value += 1
    # Choosing by pid alone (one_core's fallback), two workers could share a core.
    with contextlib.suppress(OSError):
        os.sched_setaffinity(0, {cpus[index % len(cpus)]})


def _execute_in_worker(case: StudyCase) -> CaseResult:
    return execute_case(case, _WORKER_STOP)


class LocalBackend(_Backend):
    """A pool of ``workers`` processes (default: one per core), started on first use.

    Workers are spawned, not forked: a fork would copy whatever threads the parent runs (a
    progress bar's) mid-lock. On ``stop`` or Ctrl-C the queued cases are cancelled and the
    running ones end at their next sample, so the study stops within one case's sample time.
    """

    name = "local processes"

    def __init__(self, workers: int | None = None):
        self.workers = max(1, workers or len(_cpus()))
        self._context = multiprocessing.get_context("spawn")
        self._stop = self._context.Event()
        self._pool: ProcessPoolExecutor | None = None

    def _ensure_pool(self) -> ProcessPoolExecutor:
        if self._pool is None:
            counter = self._context.Value("i", 0)
            self._pool = ProcessPoolExecutor(
                max_workers=self.workers, mp_context=self._context,
                initializer=_init_worker, initargs=(counter, self._stop))
        return self._pool

    def run(self, cases: Sequence[StudyCase],
            stop: threading.Event) -> Iterator[tuple[int, CaseResult]]:
        pool = self._ensure_pool()
        self._stop.clear()
        futures = {pool.submit(_execute_in_worker, case): i for i, case in enumerate(cases)}
        pending = set(futures)
        try:
            while pending and not stop.is_set():
                done, pending = wait(pending, timeout=POLL_S, return_when=FIRST_COMPLETED)
                for future in sorted(done, key=futures.__getitem__):
                    yield futures[future], future.result()
        finally:
            if pending:
                self._stop.set()  # the running cases end at their next sample
                for future in pending:
                    future.cancel()
                wait(pending)
                self._stop.clear()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


def _cpus() -> list[int]:
    if hasattr(os, "sched_getaffinity"):
        return sorted(os.sched_getaffinity(0))
    return list(range(os.cpu_count() or 1))


# -- Dask -------------------------------------------------------------------------------------

def _import_distributed():
    try:
        import distributed
    except ImportError:
        raise ConfigError("needs Dask: install the 'cluster' extra (pip install "
                          "'vbs-hil[cluster]', or make)", field="--dask") from None
    return distributed


def parse_dask_spec(spec: str) -> tuple[str, int | None]:
    """``("local", N or None)`` for ``local[:N]``, else ``("address", None)`` for a
    ``tcp://`` or ``tls://`` scheduler address.

    Raises:
        ConfigError: for anything else, naming ``--dask`` and what is allowed.
    """
    if spec == "local" or spec.startswith("local:"):
        count = spec.partition(":")[2]
        if not count:
            return "local", None
        if not count.isdigit() or not 1 <= int(count) <= 256:
            raise ConfigError(f"got {spec!r}; expected local or local:N with N from 1 to 256",
                              field="--dask")
        return "local", int(count)
    scheme, sep, rest = spec.partition("://")
    host, colon, port = rest.rpartition(":")
    if not sep or scheme not in ("tcp", "tls") or not host or not colon or not port.isdigit():
        raise ConfigError(f"got {spec!r}; expected a scheduler address tcp://HOST:PORT (or "
                          "tls://) or local[:N]", field="--dask")
    return "address", None


class DaskBackend(_Backend):
    """Cases as Dask tasks, on a scheduler at ``address`` or on a ``LocalCluster`` of
    ``workers`` single-threaded processes (``address`` ``local``) bound to 127.0.0.1.

    A remote cluster's workers should run one thread each (``dask worker --nthreads 1``): a
    fast run is one Python thread plus the stub's, and more threads in one process only share
    its GIL. On ``stop`` the queued tasks are cancelled; a task already running on a remote
    worker finishes there (Dask cannot interrupt it) but is not reported.
    """

    name = "dask"

    def __init__(self, address: str = "local", workers: int | None = None,
                 connect_timeout_s: float = 10.0):
        distributed = _import_distributed()
        self._cluster = None
        if address == "local":
            self.workers = max(1, workers or len(_cpus()))
            self._cluster = distributed.LocalCluster(
                n_workers=self.workers, threads_per_worker=1, processes=True,
                host="127.0.0.1", dashboard_address=None, silence_logs=40)
            address = self._cluster.scheduler_address
            self.name = "dask LocalCluster"
        try:
            self._client = distributed.Client(address, timeout=connect_timeout_s,
                                              set_as_default=False)
        except (OSError, TimeoutError) as error:
            if self._cluster is not None:
                self._cluster.close()
            raise ConfigError(f"cannot reach a Dask scheduler at {address}: {error}",
                              field="--dask") from None
        self.address = address
        if self._cluster is None:
            self.workers = sum(self._client.nthreads().values()) or 1
            self.name = f"dask {address}"

    def run(self, cases: Sequence[StudyCase],
            stop: threading.Event) -> Iterator[tuple[int, CaseResult]]:
        distributed = _import_distributed()
        batch = uuid.uuid4().hex[:12]
        futures = [self._client.submit(execute_case, case, key=f"hil-case-{batch}-{i}",
                                       pure=False)
                   for i, case in enumerate(cases)]
        position = {f.key: i for i, f in enumerate(futures)}
        ready = distributed.as_completed(futures, loop=self._client.loop)
        left = set(futures)
        try:
            while left and not stop.is_set():
                done = ready.next_batch(block=False)
                if not done:
                    time.sleep(POLL_S / 4)
                    continue
                for future in done:
                    left.discard(future)
                    yield position[future.key], self._result(future, cases[position[future.key]])
                    future.release()
        finally:
            if left:
                self._client.cancel(list(left))

    @staticmethod
    def _result(future: Any, case: StudyCase) -> CaseResult:
        distributed = _import_distributed()
        try:
            return future.result()
        except distributed.KilledWorker as error:
            # Dask gave up on it after several workers died running it: no verdict, no pass.
            return CaseResult(case, "error", error=f"every worker that ran it died: {error}")

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self._client.close()
        if self._cluster is not None:
            with contextlib.suppress(Exception):
                self._cluster.close()
            self._cluster = None


def open_backend(dask: str | None = None, workers: int | None = None) -> _Backend:
    """The backend ``--dask`` and ``--workers`` ask for: Dask if ``dask`` is given, else local
    processes, or this process for one worker."""
    if dask is not None:
        kind, count = parse_dask_spec(dask)
        if kind == "local":
            return DaskBackend("local", count or workers)
        return DaskBackend(dask)
    if workers == 1:
        return InProcessBackend()
    return LocalBackend(workers)
