"""Experiments run through the service: the Cranfield pose-correction experiment (`cadloc experiment
cranfield`) as a bounded job, with its figures.

Bounded before any work: runs x placed parts must stay under `max_experiment_placements`, and at most
`max_experiment_queue` jobs wait or run. One experiment runs at a time, in a child process (a fresh
interpreter, so the service's threads and its GIL are left alone), on the features of the preloaded Cranfield parts; a
job that outlives `experiment_timeout` is stopped and marked failed.

Jobs and their results are files, not rows (the database and its migrations belong to the service
edge): `<data_dir>/experiments/<id>/job.json` (the job), `result.json` (the experiment's summary, the
contract's document) and `figures/<instance>.png` (the seed paper's figures, `alignment/plots.py`).
Every file is written to a temporary name in the same folder and renamed into place, so a reader never
sees half a file; the figures arrive as one folder rename. A job left queued or running by a stop is
queued again when the runner starts.
"""

from __future__ import annotations

import json
import logging
import os
import pickle
import queue
import shutil
import subprocess
import sys
import tempfile
import threading
import traceback
import uuid
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field
from pydantic_settings import BaseSettings, SettingsConfigDict

from cadloc.cad.model import PartFeatures

log = logging.getLogger("cadloc.service.experiments")

JOB_ID_PATTERN = r"^[0-9a-f]{32}$"
STATUSES = ("queued", "running", "done", "failed")


class ExperimentLimits(BaseSettings):
    """From the environment (prefix CADLOC_): the largest experiment (runs x placed parts), how many
    jobs may wait or run at once, and how long one may run (s)."""

    model_config = SettingsConfigDict(env_prefix="CADLOC_")

    max_experiment_placements: int = Field(900, ge=1)
    max_experiment_queue: int = Field(4, ge=1)
    experiment_timeout: float = Field(900.0, gt=0)


class ExperimentRequest(BaseModel):
    """`POST /v1/experiments`: the options of `cadloc experiment cranfield`."""

    model_config = ConfigDict(extra="forbid")

    experiment: Literal["cranfield"] = "cranfield"
    runs: int = Field(20, ge=1, le=1_000_000, description="observations of the whole assembly")
    seed: int = Field(0, ge=0, le=2**32 - 1)
    noise: str = Field(
        "table1", min_length=1, max_length=64, description="table1, stress, mild; each also with -zero-mean"
    )
    told: Literal["matched", "zero-mean"] = "matched"
    method: Literal["ours", "nearest"] = "ours"


class Figure(BaseModel):
    instance: str
    href: str


class ExperimentJob(BaseModel):
    """An experiment job; `result` is the experiment's summary (the contract's document) once done."""

    id: str
    status: Literal["queued", "running", "done", "failed"]
    created: str
    started: str | None = None
    finished: str | None = None
    request: ExperimentRequest
    placements: int
    detail: str | None = None
    result: dict[str, Any] | None = None
    figures: list[Figure] = []


class ExperimentList(BaseModel):
    items: list[ExperimentJob]


class TooLargeExperiment(Exception):
    """runs x parts past the limit (413)."""

    def __init__(self, detail: str) -> None:
        super().__init__(detail)
        self.detail = detail


class QueueFull(Exception):
    """Too many experiments waiting or running (429, retry later)."""

    def __init__(self, detail: str) -> None:
        super().__init__(detail)
        self.detail = detail


class NotAvailable(Exception):
    """The experiment cannot run in this service (409): the Cranfield parts are not loaded."""

    def __init__(self, detail: str) -> None:
        super().__init__(detail)
        self.detail = detail


def _now() -> str:
    return datetime.now(UTC).isoformat()


def write_atomic(path: Path, data: bytes) -> None:
    """Write `data` to `path` through a temporary file in the same folder and a rename."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _write_json(path: Path, doc: dict[str, Any]) -> None:
    write_atomic(path, json.dumps(doc).encode())


def placed_parts() -> int:
    """How many parts each Cranfield run places and judges (every instance but the base)."""
    from cadloc.cad.cranfield import cranfield_layout

    instances, _ = cranfield_layout()
    return len(instances) - 1


def _child(work: str) -> None:
    """Child-process side: run the experiment of `work/input.pickle` (the request and the features),
    write `result.json` and `figures/` into `work`, or `error.txt` (one line first) and exit 1."""
    out = Path(work)
    try:
        from cadloc.alignment.experiment import ExperimentConfig, run_experiment
        from cadloc.alignment.plots import write_plots
        from cadloc.cad.cranfield import cranfield_layout

        with open(out / "input.pickle", "rb") as fh:
            request, features = pickle.load(fh)
        instances, sequence = cranfield_layout()
        config = ExperimentConfig(
            runs=request["runs"],
            seed=request["seed"],
            noise=request["noise"],
            told=request["told"],
            method=request["method"],
            workers=1,
        )
        res = run_experiment(features, instances, sequence, config)
        write_plots(res, out / "figures")
        res.pop("runs_data", None)
        _write_json(out / "result.json", res)
    except BaseException as exc:  # the job says what happened; the service goes on
        (out / "error.txt").write_text(f"{type(exc).__name__}: {exc}\n{traceback.format_exc()}")
        raise SystemExit(1) from None


class ExperimentRunner:
    """Experiment jobs under `root` (one folder each), run one at a time by a worker thread that
    supervises a child process. `features()` gives the Cranfield features by product name."""

    def __init__(
        self, root: Path, features: Callable[[], dict[str, PartFeatures]], limits: ExperimentLimits | None = None
    ) -> None:
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        self.features = features
        self.limits = limits or ExperimentLimits()
        self._lock = threading.Lock()
        self._queue: queue.Queue[str | None] = queue.Queue()
        self._child: subprocess.Popen[bytes] | None = None
        self._stopped = threading.Event()
        self._thread = threading.Thread(target=self._work, name="cadloc-experiments", daemon=True)
        self._thread.start()
        self.resume()

    # -- reading ------------------------------------------------------------------------------------
    def _folder(self, jid: str) -> Path:
        return self.root / jid

    def _read(self, jid: str) -> dict[str, Any] | None:
        try:
            doc: dict[str, Any] = json.loads((self._folder(jid) / "job.json").read_text())
            return doc
        except (FileNotFoundError, NotADirectoryError, json.JSONDecodeError):
            return None

    def get(self, jid: str) -> ExperimentJob | None:
        """The job with its result and figures once done; None if there is no such job."""
        if not _valid_id(jid):
            return None
        doc = self._read(jid)
        if doc is None:
            return None
        job = ExperimentJob.model_validate(doc)
        if job.status == "done":
            job.result = json.loads((self._folder(jid) / "result.json").read_text())
            job.figures = [
                Figure(instance=name, href=f"/v1/experiments/{jid}/figures/{name}.png")
                for name in self.figure_names(jid)
            ]
        return job

    def figure_names(self, jid: str) -> list[str]:
        """The instances that have a figure, in the experiment's part order."""
        folder = self._folder(jid) / "figures"
        if not _valid_id(jid) or not folder.is_dir():
            return []
        present = {p.stem for p in folder.glob("*.png")}
        try:
            order = list(json.loads((self._folder(jid) / "result.json").read_text())["parts"])
        except (FileNotFoundError, KeyError, json.JSONDecodeError):
            order = sorted(present)
        return [n for n in order if n in present]

    def figure(self, jid: str, name: str) -> Path | None:
        """The PNG of one instance's figure (only names the job lists: nothing else is served)."""
        if name not in self.figure_names(jid):
            return None
        return self._folder(jid) / "figures" / f"{name}.png"

    def recent(self, limit: int = 50) -> list[ExperimentJob]:
        """The jobs, newest first."""
        docs = [d for d in (self._read(p.name) for p in self.root.iterdir() if _valid_id(p.name)) if d]
        docs.sort(key=lambda d: d["created"], reverse=True)
        return [j for j in (self.get(d["id"]) for d in docs[:limit]) if j is not None]

    # -- writing ------------------------------------------------------------------------------------
    def submit(self, request: ExperimentRequest) -> ExperimentJob:
        """Check the bounds, store the job, queue it. Raises TooLargeExperiment, QueueFull, NotAvailable,
        or the alignment's InvalidNoise for an unknown noise level."""
        from cadloc.alignment.noise import noise_model

        per_run = placed_parts()
        placements = request.runs * per_run
        cap = self.limits.max_experiment_placements
        if placements > cap:
            raise TooLargeExperiment(
                f"{request.runs} runs of {per_run} parts are {placements} placements, more than the limit of "
                f"{cap} (CADLOC_MAX_EXPERIMENT_PLACEMENTS): at most {cap // per_run} runs."
            )
        noise_model(request.noise)  # an unknown level is refused before anything is stored
        self.features()  # the parts must be there (NotAvailable otherwise)
        with self._lock:
            waiting = sum(1 for j in self._jobs() if j["status"] in ("queued", "running"))
            if waiting >= self.limits.max_experiment_queue:
                raise QueueFull(
                    f"{waiting} experiments are already queued or running (the limit is "
                    f"{self.limits.max_experiment_queue}); retry when one has finished."
                )
            jid = uuid.uuid4().hex
            folder = self._folder(jid)
            folder.mkdir()
            doc = {
                "id": jid,
                "status": "queued",
                "created": _now(),
                "request": request.model_dump(),
                "placements": placements,
            }
            _write_json(folder / "job.json", doc)
        self._queue.put(jid)
        job = self.get(jid)
        assert job is not None
        return job

    def _jobs(self) -> list[dict[str, Any]]:
        return [d for d in (self._read(p.name) for p in self.root.iterdir() if _valid_id(p.name)) if d]

    def _update(self, jid: str, **fields: Any) -> None:
        with self._lock:
            doc = self._read(jid)
            if doc is None:
                return
            doc.update(fields)
            _write_json(self._folder(jid) / "job.json", doc)

    def resume(self) -> int:
        """Queue again the jobs a stop left queued or running (oldest first); returns how many."""
        left = sorted((j for j in self._jobs() if j["status"] in ("queued", "running")), key=lambda j: j["created"])
        for j in left:
            self._update(j["id"], status="queued", started=None)
            self._queue.put(j["id"])
        return len(left)

    def _work(self) -> None:
        while not self._stopped.is_set():
            jid = self._queue.get()
            if jid is None:
                return
            try:
                self._run(jid)
            except Exception as exc:  # a bug: the job says so, the runner goes on
                log.exception("experiment %s failed", jid)
                self._update(jid, status="failed", finished=_now(), detail=f"internal error: {exc}")

    def _run(self, jid: str) -> None:
        doc = self._read(jid)
        if doc is None or doc["status"] not in ("queued", "running"):
            return
        folder = self._folder(jid)
        work = Path(tempfile.mkdtemp(dir=folder, prefix=".work-"))
        try:
            features = self.features()
            if self._stopped.is_set():
                return
            self._update(jid, status="running", started=_now())
            with open(work / "input.pickle", "wb") as fh:
                pickle.dump((doc["request"], features), fh, protocol=pickle.HIGHEST_PROTOCOL)
            # a fresh interpreter (not multiprocessing: its spawn re-imports the service's __main__)
            code = f"from cadloc.service.experiments import _child; _child({str(work)!r})"
            child = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.DEVNULL)
            self._child = child
            try:
                rc = child.wait(self.limits.experiment_timeout)
            except subprocess.TimeoutExpired:
                child.kill()
                child.wait()
                if self._stopped.is_set():
                    return  # a stop: left "running", queued again at the next start
                raise _Failed(f"The experiment did not finish within {self.limits.experiment_timeout:g} s.") from None
            if self._stopped.is_set() and rc != 0:
                return
            if rc != 0:
                err = work / "error.txt"
                why = err.read_text().splitlines()[0] if err.exists() else f"exit code {rc}"
                raise _Failed(f"The experiment failed: {why}")
            shutil.rmtree(folder / "figures", ignore_errors=True)
            os.replace(work / "figures", folder / "figures")
            os.replace(work / "result.json", folder / "result.json")
            self._update(jid, status="done", finished=_now(), detail=None)
        except _Failed as exc:
            self._update(jid, status="failed", finished=_now(), detail=str(exc))
        except NotAvailable as exc:
            self._update(jid, status="failed", finished=_now(), detail=exc.detail)
        finally:
            self._child = None
            shutil.rmtree(work, ignore_errors=True)

    def shutdown(self) -> None:
        """Stop the worker and any running child (its job is queued again at the next start)."""
        self._stopped.set()
        child = self._child
        if child is not None and child.poll() is None:
            child.kill()
        self._queue.put(None)
        self._thread.join(timeout=10)


class _Failed(Exception):
    pass


def _valid_id(jid: str) -> bool:
    return len(jid) == 32 and all(c in "0123456789abcdef" for c in jid)
