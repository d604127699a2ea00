"""Where the landings of ``aaal grid``, ``sweep`` and ``table`` run: local processes or Dask.

One interface, two backends, chosen by the command-line flags of :func:`add_executor_args`:

* :class:`LocalExecutor` (default): a process pool on this machine, ``--jobs auto`` = all
  cores. A worker process that dies (segfault, OOM kill) breaks a ``ProcessPoolExecutor`` and
  every task then in it; those cells are *lost*, the pool is rebuilt, and each lost cell is
  run once more **alone** in a one-process pool, so the cell that kills its worker is told
  apart from the innocent ones that happened to run beside it. A cell lost twice is an error.
* :class:`DaskExecutor` (``--scheduler ADDRESS``, the ``aaal[cluster]`` extra): an existing
  Dask cluster through ``distributed``. A dead worker is the scheduler's business: it
  reschedules the tasks that were assigned to it up to its ``distributed.scheduler.
  allowed-failures`` times (Dask's default is 3; set it to 1 for "retried once",
  docs/benchmark.md) and then fails them with ``KilledWorker``, which becomes the cell's
  error. Cells are fed one per worker thread, so a death is charged to few cells.

A cell's value depends only on its argument (the scenario, its overrides and its seed), never
on the backend, the worker count or the order in which cells finish: results carry the index
of their argument. An exception raised by the cell itself is deterministic and is not retried.
"""

from __future__ import annotations

import argparse
import collections
import concurrent.futures as cf
import os
import signal
import threading
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any

WORKER_DIED = "worker process died"


@dataclass(frozen=True)
class CellResult:
    """The outcome of one cell: its ``value``, or ``error`` (a readable sentence)."""

    index: int
    value: Any = None
    error: str | None = None

    @property
    def ok(self) -> bool:
        return self.error is None


class ExecutorClosed(RuntimeError):
    """The executor was closed (Ctrl-C) while cells were still wanted."""


def _describe(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}"


class Executor:
    """Runs ``fn(arg)`` for many arguments on ``workers`` parallel workers."""

    kind = "?"
    workers = 1

    def imap(self, fn: Callable[[Any], Any], args: Sequence[Any]) -> Iterator[CellResult]:
        """Results as they finish (any order), one per argument."""
        raise NotImplementedError

    def map(self, fn: Callable[[Any], Any], args: Sequence[Any]) -> list[CellResult]:
        """Results in the order of ``args``."""
        out: list[CellResult | None] = [None] * len(args)
        for r in self.imap(fn, args):
            out[r.index] = r
        return [r for r in out if r is not None]

    def close(self, cancel: bool = False) -> None:
        """Release the workers; ``cancel`` stops the cells still running (Ctrl-C)."""

    def describe(self) -> str:
        return f"{self.kind}, {self.workers} worker{'s' if self.workers != 1 else ''}"

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(cancel=exc_type is not None)


def _worker_init() -> None:
    """Every local worker process: Ctrl-C is the parent's to handle (it keeps the rows done
    and stops the workers), and numpy's BLAS runs on one thread. A landing does only small
    vector algebra; OpenBLAS's own threads (one per core by default, inherited through fork)
    then only contend with the other workers: measured with bench/grid_scaling.py, two workers
    ran each landing 2–4 times slower than one until this was set (Dask's nanny sets the
    same through OMP_NUM_THREADS/OPENBLAS_NUM_THREADS=1)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    from threadpoolctl import threadpool_limits
    threadpool_limits(limits=1)


def _noop(_: int) -> int:
    return os.getpid()


class LocalExecutor(Executor):
    """A process pool on this machine; safe to share between threads (``aaal table``)."""

    kind = "local"

    def __init__(self, workers: int) -> None:
        if workers < 1:
            raise ValueError(f"--jobs must be at least 1, got {workers}")
        self.workers = workers
        self._lock = threading.Lock()
        self._closed = False
        self._isolated: set[cf.ProcessPoolExecutor] = set()
        self._pool = self._new_pool(workers)

    @staticmethod
    def _new_pool(n: int) -> cf.ProcessPoolExecutor:
        pool = cf.ProcessPoolExecutor(n, initializer=_worker_init)
        # start every worker now, from the calling thread: forking later from a thread of
        # ``aaal table`` could copy a lock held by another thread
        list(pool.map(_noop, range(n)))
        return pool

    def _submit(self, fn: Callable[[Any], Any], arg: Any) -> tuple[cf.Future, Any]:
        with self._lock:
            if self._closed:
                raise ExecutorClosed("the executor was closed")
            pool = self._pool
        try:
            return pool.submit(fn, arg), pool
        except BrokenProcessPool:
            fut: cf.Future = cf.Future()
            fut.set_exception(BrokenProcessPool(WORKER_DIED))
            return fut, pool

    def _renew(self, broken: Any) -> None:
        """Replace the pool once, however many threads saw it break."""
        with self._lock:
            if self._closed or self._pool is not broken:
                return
            self._pool = self._new_pool(self.workers)
        broken.shutdown(wait=False, cancel_futures=True)

    def _run_alone(self, fn: Callable[[Any], Any], items: list[tuple[int, Any]]
                   ) -> list[CellResult]:
        """The second and last try of lost cells, each in its own one-process pool."""
        pools = []
        with self._lock:
            if self._closed:
                raise ExecutorClosed("the executor was closed")
            for _ in items:
                pools.append(cf.ProcessPoolExecutor(1, initializer=_worker_init))
            self._isolated.update(pools)
        try:
            futs = [p.submit(fn, arg) for p, (_, arg) in zip(pools, items, strict=True)]
            out = []
            for (i, _), f in zip(items, futs, strict=True):
                try:
                    out.append(CellResult(i, f.result()))
                except BrokenProcessPool:
                    out.append(CellResult(i, error=f"{WORKER_DIED} twice (retried once alone)"))
                except Exception as exc:  # the cell's own error is its result
                    out.append(CellResult(i, error=_describe(exc)))
            return out
        finally:
            with self._lock:
                self._isolated.difference_update(pools)
            for p in pools:
                p.shutdown(wait=False, cancel_futures=True)

    def imap(self, fn: Callable[[Any], Any], args: Sequence[Any]) -> Iterator[CellResult]:
        todo = collections.deque(enumerate(args))
        running: dict[cf.Future, tuple[int, Any]] = {}
        pools: dict[cf.Future, Any] = {}
        try:
            while todo or running:
                # at most one cell per worker in flight: a dying worker then costs few cells
                while todo and len(running) < self.workers:
                    i, arg = todo.popleft()
                    fut, pool = self._submit(fn, arg)
                    running[fut] = (i, arg)
                    pools[fut] = pool
                done, _ = cf.wait(running, return_when=cf.FIRST_COMPLETED)
                lost: list[tuple[int, Any]] = []
                for f in done:
                    i, arg = running.pop(f)
                    pool = pools.pop(f)
                    try:
                        value = f.result()
                    except BrokenProcessPool:
                        if self._closed:
                            raise ExecutorClosed("the executor was closed") from None
                        lost.append((i, arg))
                        self._renew(pool)
                        continue
                    except cf.CancelledError:
                        raise ExecutorClosed("the executor was closed") from None
                    except Exception as exc:  # the cell's own error: no retry
                        yield CellResult(i, error=_describe(exc))
                        continue
                    yield CellResult(i, value)
                if lost:
                    yield from self._run_alone(fn, lost)
        finally:
            for f in running:
                f.cancel()

    def close(self, cancel: bool = False) -> None:
        with self._lock:
            self._closed = True
            pools = [self._pool, *self._isolated]
        for pool in pools:
            if cancel:
                # ProcessPoolExecutor cannot stop a running task (terminate_workers() is
                # Python 3.14's): end the worker processes so Ctrl-C does not wait a landing
                for proc in list(getattr(pool, "_processes", {}).values()):
                    proc.terminate()
            pool.shutdown(wait=not cancel, cancel_futures=True)


class DaskExecutor(Executor):
    """Cells on an existing Dask cluster (``distributed.Client(address)``)."""

    kind = "dask"

    def __init__(self, address: str, timeout_s: float = 30.0) -> None:
        try:
            from distributed import Client
        except ImportError:
            raise ImportError("--scheduler needs the Dask extra: pip install 'aaal[cluster]'"
                              ) from None
        self.address = address
        self.client = Client(address, timeout=timeout_s, set_as_default=False)
        self.client.wait_for_workers(1, timeout=timeout_s)
        self.workers = max(1, sum(self.client.nthreads().values()))
        self._batch = 0

    def imap(self, fn: Callable[[Any], Any], args: Sequence[Any]) -> Iterator[CellResult]:
        from distributed import as_completed

        self._batch += 1
        tag = f"aaal-{os.getpid()}-{id(self)}-{self._batch}"
        todo = collections.deque(enumerate(args))
        index: dict[str, int] = {}
        # one cell per worker thread: the scheduler charges a worker's death to every task
        # assigned to it, so a cell queued behind a killing one would be charged too
        window = self.workers
        ac = as_completed(loop=self.client.loop)
        live = []

        def feed(n: int) -> None:
            for _ in range(n):
                if not todo:
                    return
                i, arg = todo.popleft()
                fut = self.client.submit(fn, arg, key=f"{tag}-{i}", pure=False)
                index[fut.key] = i
                live.append(fut)
                ac.add(fut)

        try:
            feed(window)
            for fut in ac:
                i = index.pop(fut.key)
                live.remove(fut)
                if fut.status == "finished":
                    yield CellResult(i, fut.result())
                elif fut.status == "cancelled":
                    raise ExecutorClosed("the cell was cancelled on the cluster")
                else:
                    exc = fut.exception()
                    name = type(exc).__name__
                    yield CellResult(i, error=(f"{WORKER_DIED} (Dask {name}: {exc})"
                                               if name == "KilledWorker" else _describe(exc)))
                fut.release()
                feed(1)
        finally:
            if live:
                self.client.cancel(live)

    def close(self, cancel: bool = False) -> None:
        self.client.close()

    def describe(self) -> str:
        return f"dask at {self.address}, {self.workers} worker threads"


def parse_jobs(text: str) -> int:
    """``--jobs``: a positive count or ``auto`` (every core of this machine)."""
    if text == "auto":
        return max(1, os.cpu_count() or 1)
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer or 'auto', got {text!r}"
                                         ) from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer or 'auto', got {n}")
    return n


def add_executor_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("where the landings run")
    g.add_argument("--jobs", type=parse_jobs, default="auto", metavar="N|auto",
                   help="local worker processes (default auto: every core)")
    g.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run on an existing Dask cluster instead, e.g. tcp://head:8786 "
                        "(needs pip install 'aaal[cluster]'; see docs/benchmark.md)")


def make_executor(args: argparse.Namespace) -> Executor:
    """The executor the flags of :func:`add_executor_args` ask for."""
    if getattr(args, "scheduler", None):
        return DaskExecutor(args.scheduler)
    jobs = args.jobs if isinstance(args.jobs, int) else parse_jobs(args.jobs)
    return LocalExecutor(jobs)

