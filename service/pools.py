"""The bounded pools: kernel children (STEP extraction) and correction processes.

Each pool runs at most `workers` jobs at once and admits at most `workers + queue` (running and
waiting); a request past that gets 503 with Retry-After, the only 5xx the service sends on purpose.
"""

from __future__ import annotations

import asyncio
import logging
import multiprocessing
import threading
import time
from collections.abc import Iterator
from concurrent.futures import Future, ProcessPoolExecutor, ThreadPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from typing import Any

from cadloc.cad.features import ExtractOptions
from cadloc.cad.model import PartFeatures
from cadloc.cad.sandbox import extract_sandboxed
from cadloc.cad.step_import import sniff

from .storage.errors import Busy
from .workers import correct_and_store, init_worker, ping

log = logging.getLogger("cadloc.service.pools")


class Admission:
    """`workers + queue` slots; `admit()` takes one for the duration of a job or raises Busy."""

    def __init__(self, what: str, workers: int, queue: int, retry_after: int) -> None:
        self.what = what
        self.workers = max(1, workers)
        self.capacity = self.workers + max(0, queue)
        self.retry_after = retry_after
        self._slots = threading.BoundedSemaphore(self.capacity)
        self._lock = threading.Lock()
        self.admitted = 0

    def _busy(self) -> Busy:
        return Busy(
            f"The {self.what} is busy: {self.capacity} jobs are running or waiting "
            f"({self.workers} at a time); try again in {self.retry_after} s.",
            self.retry_after,
        )

    def refuse_if_full(self) -> None:
        """Busy now if no slot is free (a cheap test before a request body is read)."""
        if self.admitted >= self.capacity:
            raise self._busy()

    @contextmanager
    def admit(self, wait: bool = False) -> Iterator[None]:
        if not self._slots.acquire(blocking=wait):
            raise self._busy()
        with self._lock:
            self.admitted += 1
        try:
            yield
        finally:
            with self._lock:
                self.admitted -= 1
            self._slots.release()

    def state(self) -> dict[str, int]:
        return {"workers": self.workers, "capacity": self.capacity, "admitted": self.admitted}


class KernelPool(Admission):
    """STEP extraction, each file's kernel in its own limited child process, `workers` at a time,
    shared by uploads (which get 503 when it is full) and batch jobs (which wait for a slot)."""

    def __init__(self, workers: int, queue: int, timeout: float, memory_mb: int) -> None:
        super().__init__("kernel pool", workers, queue, retry_after=10)
        self.timeout = timeout
        self.memory_mb = memory_mb
        self._executor: ThreadPoolExecutor | None = None
        self._create_lock = threading.Lock()

    def extract(self, data: bytes, filename: str) -> Future[list[PartFeatures]]:
        """Extract in a child (call inside `admit`). Bytes that are plainly not a STEP file are refused
        here, without a child (the same CadError the kernel side would raise)."""
        sniff(data, filename)
        with self._create_lock:
            if self._executor is None:
                self._executor = ThreadPoolExecutor(self.workers, thread_name_prefix="cadloc-kernel")
            executor = self._executor
        return executor.submit(
            extract_sandboxed, data, filename, ExtractOptions(mesh=True), self.timeout, self.memory_mb
        )

    def shutdown(self) -> None:
        with self._create_lock:
            if self._executor is not None:
                self._executor.shutdown(wait=False, cancel_futures=True)
                self._executor = None


class CorrectionPool(Admission):
    """Corrections in worker processes (off the event loop's process and its GIL). `start(warm)` starts
    every worker at once, each reading the plans of the `warm` assemblies before its first job; without
    it the pool starts on first use (a worker then at each job that finds the others busy)."""

    def __init__(self, database_url: str, workers: int, queue: int, nice: int = 5) -> None:
        super().__init__("correction pool", workers, queue, retry_after=2)
        self.database_url = database_url
        self.nice = nice
        self.warm: tuple[str, ...] = ()
        self._executor: ProcessPoolExecutor | None = None
        self._create_lock = threading.Lock()
        self.started: list[int] = []  # the pids of the workers `start` started
        self._closed = False  # shut down: `start` starts nothing more

    def _pool(self) -> ProcessPoolExecutor:
        with self._create_lock:
            return self._make()

    def _make(self) -> ProcessPoolExecutor:
        """The executor, created if there is none (call with `_create_lock` held)."""
        if self._executor is None:
            ctx = multiprocessing.get_context("forkserver")
            ctx.set_forkserver_preload(["cadloc.service.workers"])
            self._executor = ProcessPoolExecutor(
                self.workers,
                mp_context=ctx,
                initializer=init_worker,
                initargs=(self.nice, self.database_url, self.warm),
            )
        return self._executor

    def start(self, warm: tuple[str, ...] = (), timeout: float = 300.0) -> list[int]:
        """Start every worker now, blocking until each has read the `warm` plans (its initializer) and
        answered a no-op job: the first corrections then wait for no process start, import or plan read.
        Returns the workers' pids. A pool that breaks later starts again on first use, warmed the same."""
        self.warm = tuple(warm)
        seen: set[int] = set()
        deadline = time.monotonic() + timeout
        while len(seen) < self.workers and time.monotonic() < deadline:
            # the executor starts a process for each job submitted while none is idle; a worker runs its
            # initializer before its first job, so a pid seen is a worker ready. Submitted under the lock
            # `shutdown` takes, so that no worker is started behind a shutdown's back.
            with self._create_lock:
                if self._closed:
                    break
                pool = self._make()
                futures = [pool.submit(ping) for _ in range(self.workers)]
            try:
                seen |= {f.result() for f in futures}
            except Exception:
                if self._closed:  # shut down meanwhile: its jobs were cancelled
                    break
                raise
            if len(seen) < self.workers:
                time.sleep(0.05)
        self.started = sorted(seen)
        return self.started

    def processes(self) -> int:
        """The worker processes alive now (0 before the pool starts)."""
        with self._create_lock:
            executor = self._executor
        procs = (getattr(executor, "_processes", None) or {}) if executor is not None else {}
        return sum(1 for p in list(procs.values()) if p.is_alive())

    def state(self) -> dict[str, int]:
        return {**super().state(), "processes": self.processes()}

    async def correct(self, assembly_id: str, poses: list[dict[str, Any]]) -> tuple[list[str], list[bytes]]:
        """Correct each Poses document (already checked against the assembly) and store the results (in
        the worker); the correction ids and each Correction's JSON body, in order."""
        with self.admit():
            pool = self._pool()
            try:
                fut = pool.submit(correct_and_store, self.database_url, assembly_id, poses)
                return await asyncio.wrap_future(fut)
            except BrokenProcessPool:
                log.error("a correction worker died; starting a new pool")
                with self._create_lock:
                    if self._executor is pool:
                        self._executor = None
                pool.shutdown(wait=False, cancel_futures=True)
                raise

    def shutdown(self, grace: float = 5.0) -> None:
        """Stop the workers, so that none outlives the server: waiting corrections are cancelled, running
        ones get `grace` seconds, then their processes are terminated."""
        with self._create_lock:
            self._closed = True
            executor, self._executor = self._executor, None
            if executor is None:
                return
            # ProcessPoolExecutor does not expose its processes; without joining them here a server stopped
            # by SIGTERM exits before the executor's manager thread has told them to stop, and they stay.
            procs = list((getattr(executor, "_processes", None) or {}).values())
            executor.shutdown(wait=False, cancel_futures=True)
        deadline = time.monotonic() + grace
        for proc in procs:
            proc.join(max(0.0, deadline - time.monotonic()))
            if proc.is_alive():
                proc.terminate()
                proc.join(1.0)
