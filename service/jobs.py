"""Batch jobs: the files (streamed to the blob store) and the job record are stored before the
answer; the work runs on a few job threads, each file through the shared kernel pool (or on a Dask
cluster); a job left running by a stop resumes at start. Per-file results and errors: one bad file
never fails its neighbours.

Failed files: the stored copy of a file whose extraction fails is deleted as soon as its error is
recorded, unless a stored part or another unfinished job refers to the same bytes; the error keeps
the file's name, hash and sentence."""

from __future__ import annotations

import json
import logging
import uuid
from concurrent.futures import ThreadPoolExecutor
from typing import Any

from sqlalchemy import func, select

from cadloc.cad.errors import CadError
from cadloc.cad.model import PartFeatures

from .db import JobRow
from .pools import KernelPool
from .storage import Busy, Store
from .storage.pages import newest_first

log = logging.getLogger("cadloc.service.jobs")
UNFINISHED = ("queued", "running")


def _extract_remote(data: bytes, filename: str, timeout: float, memory_mb: int) -> list[PartFeatures]:
    """Runs on a Dask worker: the kernel in a limited subprocess there (nanny workers are daemonic and
    may not fork multiprocessing children; a subprocess is fine)."""
    from cadloc.cad.features import ExtractOptions
    from cadloc.cad.sandbox import extract_sandboxed

    return extract_sandboxed(data, filename, ExtractOptions(mesh=True), timeout=timeout, memory_mb=memory_mb)


class JobRunner:
    """Runs batch jobs on a few local threads, each file's extraction through the kernel pool or, when
    `dask_scheduler` is set, on that Dask cluster: the same code path."""

    def __init__(self, store: Store, kernel: KernelPool, workers: int = 2, dask_scheduler: str | None = None) -> None:
        self.store = store
        self.kernel = kernel
        self.workers = max(1, workers)
        self._pool: ThreadPoolExecutor | None = None
        self.dask_scheduler = dask_scheduler
        self._dask: Any = None

    @property
    def dask(self) -> Any:
        """The Dask client (connected on first use), when a scheduler is configured."""
        if self._dask is None and self.dask_scheduler:
            from distributed import Client

            self._dask = Client(self.dask_scheduler, timeout=30)  # type: ignore[no-untyped-call]  # untyped library
        return self._dask

    @property
    def pool(self) -> ThreadPoolExecutor:
        if self._pool is None:
            self._pool = ThreadPoolExecutor(max_workers=self.workers, thread_name_prefix="cadloc-job")
        return self._pool

    def extract(self, data: bytes, filename: str) -> list[PartFeatures]:
        """One file's parts: on the Dask cluster, or in a kernel child (waiting for a free one)."""
        s = self.store.settings
        if self.dask_scheduler:
            fut = self.dask.submit(_extract_remote, data, filename, s.extract_timeout, s.extract_memory_mb, pure=False)
            return fut.result()  # type: ignore[no-any-return]
        with self.kernel.admit(wait=True):
            return self.kernel.extract(data, filename).result()

    def check_capacity(self) -> None:
        """Busy when `max_pending_jobs` jobs are queued or running."""
        limit = self.store.settings.max_pending_jobs
        with self.store.session() as s:
            n = s.scalar(select(func.count()).select_from(JobRow).where(JobRow.status.in_(UNFINISHED))) or 0
        if n >= limit:
            raise Busy(f"{n} batch jobs are queued or running, the limit; try again later.", retry_after=30)

    def submit(self, files: list[tuple[str, str]]) -> str:
        """A job over (file name, sha256) pairs whose bytes are in the blob store."""
        entries = [{"name": name, "sha256": sha} for name, sha in files]
        jid = str(uuid.uuid4())
        with self.store.write_session.begin() as s:
            s.add(JobRow(id=jid, status="queued", files=json.dumps(entries), results="[]", errors="[]"))
        self.pool.submit(self._run, jid)
        return jid

    def resume(self) -> int:
        """Queue again every job a stop left queued or running; returns how many."""
        with self.store.session() as s:
            ids = [r.id for r in s.scalars(select(JobRow).where(JobRow.status.in_(UNFINISHED)))]
        for jid in ids:
            self.pool.submit(self._run, jid)
        return len(ids)

    @staticmethod
    def _doc(r: JobRow) -> dict[str, Any]:
        return {
            "id": r.id,
            "status": r.status,
            "results": json.loads(r.results),
            "errors": json.loads(r.errors),
            "files": len(json.loads(r.files)),
            "created": r.created,
        }

    def get(self, jid: str) -> dict[str, Any] | None:
        with self.store.session() as s:
            r = s.get(JobRow, jid)
            return None if r is None else self._doc(r)

    def page(self, status: str | None, limit: int, after: str | None) -> tuple[list[dict[str, Any]], str | None]:
        stmt = select(JobRow)
        if status is not None:
            stmt = stmt.where(JobRow.status == status)
        with self.store.session() as s:
            rows, nxt = newest_first(s, stmt, JobRow.created, JobRow.id, limit, after)
            return [
                {"id": r.id, "status": r.status, "files": len(json.loads(r.files)), "created": r.created} for r in rows
            ], nxt

    def _run(self, jid: str) -> None:
        try:
            with self.store.write_session.begin() as s:
                r = s.get(JobRow, jid)
                if r is None:
                    return
                files = json.loads(r.files)
                results, errors = json.loads(r.results), json.loads(r.errors)
                r.status = "running"
            done = {e["index"] for e in results + errors}
            for i, f in enumerate(files):
                if i in done:
                    continue  # finished before a restart
                try:
                    data = self.store.blobs.get(f["sha256"])
                    parts = self.store.parts.ingest(data, f["name"], self.extract)
                    results.append(
                        {
                            "index": i,
                            "file": f["name"],
                            "parts": [{"id": p["id"], "name": p["name"], "sha256": p["sha256"]} for p in parts],
                        }
                    )
                except CadError as exc:
                    errors.append({"index": i, "file": f["name"], "sha256": f["sha256"], "detail": str(exc)})
                except FileNotFoundError:
                    errors.append(
                        {"index": i, "file": f["name"], "sha256": f["sha256"], "detail": "the stored copy is gone"}
                    )
                with self.store.write_session.begin() as s:
                    r = s.get(JobRow, jid)
                    assert r is not None
                    r.results, r.errors = json.dumps(results), json.dumps(errors)
            with self.store.write_session.begin() as s:
                r = s.get(JobRow, jid)
                assert r is not None
                r.status = "done"
            self._clean(files, errors)
        except Exception:  # a bug: the job says so, the service goes on
            log.exception("job %s failed", jid)
            with self.store.write_session.begin() as s:
                r = s.get(JobRow, jid)
                if r is not None:
                    r.status = "failed"

    def _clean(self, files: list[dict[str, Any]], errors: list[dict[str, Any]]) -> None:
        """Delete the stored copies of failed files that nothing else needs (see the module's policy)."""
        for e in errors:
            sha = files[e["index"]]["sha256"]
            if not self.store.parts.referenced(sha):
                self.store.blobs.delete(sha)

    def shutdown(self) -> None:
        """Stop taking jobs (a job cut short is resumed at the next start)."""
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = None
        if self._dask is not None:
            self._dask.close()
            self._dask = None
