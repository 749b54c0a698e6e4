"""Batch jobs: the files and the job record are stored before the answer; the work runs on a local
pool (each file's kernel in its own limited child process); a job left running by a stop resumes at
start. Per-file results and errors: one bad file never fails its neighbours."""

from __future__ import annotations

import json
import logging
import uuid
from concurrent.futures import ThreadPoolExecutor

from sqlalchemy import select

from cadloc.cad.errors import CadError

from .db import JobRow

log = logging.getLogger("cadloc.service.jobs")


def _extract_remote(data: bytes, filename: str, timeout: float, memory_mb: int):
    """Runs on a Dask worker: the kernel in a limited subprocess there (nanny workers are daemonic and
    may not fork multiprocessing children; a subprocess is fine)."""
    from cadloc.cad.features import ExtractOptions
    from cadloc.cad.sandbox import extract_sandboxed

    return extract_sandboxed(data, filename, ExtractOptions(mesh=True), timeout=timeout, memory_mb=memory_mb)


class JobRunner:
    """Runs batch jobs on a local thread pool (each file's kernel in its own child process) or, when
    `dask_scheduler` is set, sends each file's extraction to that Dask cluster: the same code path."""

    def __init__(self, store, workers: int = 2, dask_scheduler: str | None = None) -> None:
        self.store = store
        self.pool = ThreadPoolExecutor(max_workers=max(1, workers), thread_name_prefix="cadloc-job")
        self.dask = None
        if dask_scheduler:
            from distributed import Client

            self.dask = Client(dask_scheduler, timeout=30)

    def _extractor(self):
        if self.dask is None:
            return None
        s = self.store.settings

        def extract(data: bytes, filename: str):
            fut = self.dask.submit(_extract_remote, data, filename, s.extract_timeout, s.extract_memory_mb, pure=False)
            return fut.result()

        return extract

    def submit(self, files: list[tuple[str, bytes]]) -> str:
        entries = []
        for name, data in files:
            sha = self.store.blobs.put(data)
            entries.append({"name": name, "sha256": sha})
        jid = str(uuid.uuid4())
        with self.store.session.begin() as s:
            s.add(JobRow(id=jid, status="queued", files=json.dumps(entries), results="[]", errors="[]"))
        self.pool.submit(self._run, jid)
        return jid

    def resume(self) -> int:
        """Queue again every job a stop left queued or running; returns how many."""
        with self.store.session() as s:
            ids = [r.id for r in s.scalars(select(JobRow).where(JobRow.status.in_(("queued", "running"))))]
        for jid in ids:
            self.pool.submit(self._run, jid)
        return len(ids)

    def get(self, jid: str) -> dict | None:
        with self.store.session() as s:
            r = s.get(JobRow, jid)
            if r is None:
                return None
            return {"id": r.id, "status": r.status, "results": json.loads(r.results), "errors": json.loads(r.errors)}

    def _run(self, jid: str) -> None:
        try:
            with self.store.session.begin() as s:
                r = s.get(JobRow, jid)
                files = json.loads(r.files)
                results, errors = json.loads(r.results), json.loads(r.errors)
                r.status = "running"
            done = {e["index"] for e in results + errors}
            for i, f in enumerate(files):
                if i in done:
                    continue  # finished before a restart
                try:
                    parts = self.store.parts.ingest(self.store.blobs.get(f["sha256"]), f["name"], self._extractor())
                    results.append(
                        {
                            "index": i,
                            "file": f["name"],
                            "parts": [{"id": p["id"], "name": p["name"], "sha256": p["sha256"]} for p in parts],
                        }
                    )
                except CadError as exc:
                    errors.append({"index": i, "file": f["name"], "detail": str(exc)})
                with self.store.session.begin() as s:
                    r = s.get(JobRow, jid)
                    r.results, r.errors = json.dumps(results), json.dumps(errors)
            with self.store.session.begin() as s:
                s.get(JobRow, jid).status = "done"
        except Exception:  # a bug: the job says so, the service goes on
            log.exception("job %s failed", jid)
            with self.store.session.begin() as s:
                r = s.get(JobRow, jid)
                if r is not None:
                    r.status = "failed"

    def shutdown(self) -> None:
        self.pool.shutdown(wait=False, cancel_futures=True)
        if self.dask is not None:
            self.dask.close()
