"""Batches on a real Dask cluster (a scheduler and a nanny worker on loopback): the same code path."""

from __future__ import annotations

import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from cadloc.service.app import create_app
from cadloc.service.settings import Settings
from tests.alignment.builders import collared_pin
from tests.cad.builders import to_step

DASK = Path(sys.executable).with_name("dask")


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    if not DASK.exists() and not shutil.which("dask"):
        pytest.skip("the dask command is not installed")
    exe = str(DASK) if DASK.exists() else "dask"
    port = _port()
    addr = f"tcp://127.0.0.1:{port}"
    logs = tmp_path_factory.mktemp("dask")
    sched = subprocess.Popen(
        [exe, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
        stdout=open(logs / "scheduler.log", "w"),
        stderr=subprocess.STDOUT,
    )
    worker = subprocess.Popen(
        [exe, "worker", addr, "--nworkers", "1", "--nthreads", "1", "--no-dashboard", "--local-directory", str(logs)],
        stdout=open(logs / "worker.log", "w"),
        stderr=subprocess.STDOUT,
    )
    try:
        from distributed import Client

        deadline = time.time() + 120
        while True:
            try:
                with Client(addr, timeout=5) as c:
                    if c.scheduler_info()["workers"]:
                        break
            except OSError:
                pass
            assert time.time() < deadline, (logs / "worker.log").read_text()[-2000:]
            time.sleep(1)
        yield addr
    finally:
        for p in (worker, sched):
            p.terminate()
            p.wait(timeout=30)


def test_a_batch_runs_on_the_dask_cluster(cluster, tmp_path):
    pin = to_step(tmp_path, collared_pin(), name="pin").read_bytes()
    app = create_app(Settings(data_dir=tmp_path / "data", preload_cranfield=False, dask_scheduler=cluster))
    with TestClient(app) as c:
        jid = c.post("/v1/batches", files=[("files", ("pin.step", pin)), ("files", ("bad.step", b"garbage"))]).json()[
            "job"
        ]
        for _ in range(240):
            job = c.get(f"/v1/jobs/{jid}").json()
            if job["status"] in ("done", "failed"):
                break
            time.sleep(0.5)
        assert job["status"] == "done", job
        assert [r["file"] for r in job["results"]] == ["pin.step"] and job["results"][0]["parts"]
        assert [e["file"] for e in job["errors"]] == ["bad.step"]
        # the work ran on the cluster: its scheduler saw the extraction tasks
        prefixes = app.state.jobs.dask.run_on_scheduler(lambda dask_scheduler: list(dask_scheduler.task_prefixes))
        assert "extract_remote" in prefixes
        app.state.jobs.shutdown()
