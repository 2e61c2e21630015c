"""Where the jobs of a batch run: a local process pool, a Dask LocalCluster, or a Dask scheduler.

Every backend runs a module-level function over a list of picklable tasks, one task per worker
at a time, and yields ``(index, value)`` as tasks finish, in completion order; a task whose worker
died (killed, out of memory) more often than ``retries`` allows yields a :class:`WorkerLost` instead
of a value. Dask is imported only by the two Dask backends (``pip install calibtool[fleet]``).

* :class:`ProcessPool`: ``concurrent.futures`` on a ``forkserver`` context: one clean server
  process imports the solve's libraries once (``PRELOAD``; 5-10 s of gtsam, open3d, KISS-ICP), and
  every worker is forked from it, not from the parent and its threads (progress bar, Dask). A
  worker that dies breaks the pool; the pool is rebuilt and the tasks it held are submitted again.
* :class:`DaskBackend`: ``client.submit(..., retries=)``; the scheduler moves the tasks of a lost
  worker to another one by itself (up to ``distributed.scheduler.allowed-failures`` deaths).
"""

from __future__ import annotations

import asyncio
import logging
import multiprocessing
import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any

from calibtool.errors import BatchError, one_line

THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
PRELOAD = [  # what a solve imports, most of it lazily (so that `calibtool --help` stays fast)
    "calibtool.batch.job",
    "calibtool.pipeline.solve",
    "calibtool.pipeline.belief",
    "calibtool.solver.solve",
    "calibtool.report.run_dir",
    "kiss_icp.kiss_icp",
    "open3d",
]
FLEET_HINT = "pip install calibtool[fleet]"


@dataclass(frozen=True)
class WorkerLost:
    """A task that did not return: its worker died ``attempts`` times, or the backend lost it."""

    reason: str
    attempts: int


class ProcessPool:
    """``workers`` processes on this machine (BLAS limited to one thread each)."""

    kind = "process pool"

    def __init__(self, workers: int, retries: int = 2) -> None:
        self.workers = max(1, int(workers))
        self.retries = retries
        self.threads_per_job = max(1, (os.cpu_count() or 1) // self.workers)
        self._pool: ProcessPoolExecutor | None = None
        self._env: dict[str, str | None] = {}

    def __enter__(self) -> ProcessPool:
        self._env = {v: os.environ.get(v) for v in THREAD_VARS}
        for v in THREAD_VARS:  # the server and its workers read these before numpy loads
            os.environ[v] = "1"
        return self

    def _new_pool(self) -> ProcessPoolExecutor:
        if "forkserver" in multiprocessing.get_all_start_methods():
            ctx: Any = multiprocessing.get_context("forkserver")
            ctx.set_forkserver_preload(PRELOAD)
        else:  # macOS / Windows without forkserver: a fresh interpreter per worker
            ctx = multiprocessing.get_context("spawn")
        self._pool = ProcessPoolExecutor(self.workers, mp_context=ctx)
        return self._pool

    def map_unordered(self, fn: Callable[[Any], Any], tasks: Sequence[Any]) -> Iterator[tuple[int, Any]]:
        attempts = [0] * len(tasks)
        pool = self._new_pool()
        pending: dict[Future[Any], int] = {pool.submit(fn, t): i for i, t in enumerate(tasks)}
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            lost: list[int] = []
            for f in done:
                i = pending.pop(f)
                try:
                    yield i, f.result()
                except BrokenProcessPool:
                    lost.append(i)
            if not lost:
                continue
            # the pool is broken: every task still in it is lost too; rebuild and resubmit
            lost += list(pending.values())
            pending.clear()
            pool.shutdown(wait=True, cancel_futures=True)
            pool = self._new_pool()
            for i in sorted(lost):
                attempts[i] += 1
                if attempts[i] > self.retries:
                    yield i, WorkerLost("its worker process died (killed or out of memory)", attempts[i])
                else:
                    pending[pool.submit(fn, tasks[i])] = i

    def __exit__(self, *exc: object) -> None:
        pool, self._pool = self._pool, None
        if pool is not None:
            if exc[0] is not None:  # interrupted: stop the workers now (their temporary dirs stay hidden)
                for proc in list(getattr(pool, "_processes", {}).values()):
                    proc.terminate()
            pool.shutdown(wait=True, cancel_futures=True)
        for v, old in self._env.items():
            if old is None:
                os.environ.pop(v, None)
            else:
                os.environ[v] = old


def import_distributed() -> Any:
    """``dask.distributed``, or a one-line :class:`BatchError` saying how to install it."""
    try:
        import distributed
    except ModuleNotFoundError as err:
        if (err.name or "").split(".")[0] not in ("dask", "distributed"):
            raise  # a dependency of dask is broken: show the real cause
        raise BatchError(
            f"--dask and --scheduler need dask.distributed, which is not installed; {FLEET_HINT}"
        ) from err
    return distributed


def _import_all(modules: Sequence[str]) -> str:
    """Import ``modules``; the calibtool version found (run on each Dask worker)."""
    import importlib

    for name in modules:
        importlib.import_module(name)
    return str(importlib.import_module("calibtool").__version__)


async def _probe(distributed: Any, address: str, timeout_s: float) -> None:
    """Connect to the scheduler and complete Dask's handshake within ``timeout_s``, then hang up."""
    comm = await asyncio.wait_for(distributed.comm.connect(address, timeout=timeout_s), timeout_s)
    await comm.close()


class DaskBackend:
    """Tasks on a Dask cluster: a LocalCluster of ``workers`` processes (``address`` None) or the
    scheduler at ``address`` (refused in one line when it does not answer within ``timeout_s``)."""

    def __init__(
        self,
        workers: int,
        retries: int = 2,
        address: str | None = None,
        timeout_s: float = 10.0,
        processes: bool = True,
    ) -> None:
        self.workers = max(1, int(workers))
        self.retries = retries
        self.address = address
        self.timeout_s = timeout_s
        self.processes = processes
        self.kind = f"Dask scheduler {address}" if address else "Dask LocalCluster"
        # a remote cluster's workers are started one per core (docs/batch.md)
        self.threads_per_job = 1 if address else max(1, (os.cpu_count() or 1) // self.workers)
        self._client: Any = None
        self._cluster: Any = None

    def __enter__(self) -> DaskBackend:
        distributed = import_distributed()
        if self.address is None:
            self._cluster = distributed.LocalCluster(
                n_workers=self.workers,
                threads_per_worker=1,
                processes=self.processes,
                dashboard_address=None,
                silence_logs=logging.CRITICAL,
            )
            self._client = distributed.Client(self._cluster, timeout=f"{self.timeout_s}s")
            self._preload()
            return self
        try:
            # Dask's connect timeout does not cover the handshake: a peer that accepts the TCP
            # connection but never answers would hang Client() for good; probe under a deadline
            asyncio.run(_probe(distributed, self.address, self.timeout_s))
            self._client = distributed.Client(self.address, timeout=f"{self.timeout_s}s")
        except (OSError, TimeoutError, ValueError) as err:
            raise BatchError(
                one_line(
                    f"Dask scheduler {self.address} did not answer within {self.timeout_s:g} s "
                    f"({err or type(err).__name__}); "
                    "start it with `dask scheduler` on the head node, check the address and port "
                    "(tcp://HOST:8786), or run without --scheduler"
                )
            ) from err
        info = self._client.scheduler_info()
        self.workers = max(1, sum(w.get("nthreads", 1) for w in info.get("workers", {}).values()))
        self._preload()
        return self

    def _preload(self) -> None:
        """Import the solve's libraries on every worker now, in parallel (as the process pool's
        forkserver does), so that a worker without calibtool is one line before any job starts."""
        from calibtool import __version__

        try:
            versions = self._client.run(_import_all, PRELOAD)
        except ImportError as err:
            raise BatchError(
                one_line(
                    f"a Dask worker cannot import calibtool's solve ({type(err).__name__}: {err}); install "
                    "the same calibtool version (with its system libraries) on every worker machine"
                )
            ) from err
        other = {w: v for w, v in versions.items() if v != __version__}
        if other:
            worker, version = sorted(other.items())[0]
            raise BatchError(
                f"Dask worker {worker} runs calibtool {version}, this machine {__version__}; "
                f"install calibtool {__version__} on every worker ({len(other)} differ)"
            )

    def map_unordered(self, fn: Callable[[Any], Any], tasks: Sequence[Any]) -> Iterator[tuple[int, Any]]:
        distributed = import_distributed()
        futures = self._client.map(fn, list(tasks), pure=False, retries=self.retries) if tasks else []
        index = {f.key: i for i, f in enumerate(futures)}
        try:  # results come with the completions, in batches (no round trip per task)
            for f, result in distributed.as_completed(futures, with_results=True, raise_errors=False):
                i = index[f.key]
                if f.status == "error":  # KilledWorker, a worker that cannot import calibtool, ...
                    err = result[1]
                    yield i, WorkerLost(one_line(f"{type(err).__name__}: {err}"), self.retries + 1)
                else:
                    yield i, result
        finally:
            self._client.cancel([f for f in futures if not f.done()])

    def __exit__(self, *exc: object) -> None:
        if self._client is not None:
            self._client.close()
        if self._cluster is not None:
            self._cluster.close()
        self._client = self._cluster = None
