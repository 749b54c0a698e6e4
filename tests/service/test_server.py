"""The real server, started as the README's main job does (`cadloc serve`), over a socket."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

from tests.service.servers import descendants


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_cadloc_serve_answers_over_http(tmp_path):
    port = _free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "cadloc.service.cli", "serve", "--port", str(port), "--data", str(tmp_path)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )
    try:
        deadline = time.time() + 180
        while True:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/health", timeout=2) as r:
                    assert json.load(r) == {"status": "ok"}
                break
            except OSError:
                assert proc.poll() is None, proc.stdout.read().decode()
                assert time.time() < deadline, "the server did not come up"
                time.sleep(0.5)
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/docs", timeout=5) as r:
            assert b"swagger" in r.read().lower()
        assert (tmp_path / "cadloc.sqlite3").exists()
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/v1/assemblies?name=cranfield", timeout=5) as r:
            aid = json.load(r)["items"][0]["id"]
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/v1/assemblies/{aid}", timeout=5) as r:
            base = json.load(r)["base"]
        # a correction starts the correction pool's worker processes
        body = json.dumps({"poses": {base: {"position": [0, 0, 0], "orientation": [0, 0, 0, 1]}}}).encode()
        req = urllib.request.Request(
            f"http://127.0.0.1:{port}/v1/assemblies/{aid}/corrections", body, {"Content-Type": "application/json"}
        )
        with urllib.request.urlopen(req, timeout=120) as r:
            assert r.status == 200
        below = descendants(proc.pid)
        assert below, "the correction pool started no process"
    finally:
        proc.terminate()
        proc.wait(timeout=30)
    # stopped by SIGTERM, the server leaves no process behind (its pools' workers, the forkserver)
    deadline = time.time() + 15
    while any(_alive(p) for p in below) and time.time() < deadline:
        time.sleep(0.2)
    assert not [p for p in below if _alive(p)], "processes outlived the server"
    # the preloaded assembly's id is printed at start
    assert f"preloaded assembly 'cranfield': id {aid}" in proc.stdout.read().decode()


def test_keys_create_and_serve_refuses_an_open_public_bind(tmp_path):
    r = subprocess.run(
        [sys.executable, "-m", "cadloc.service.cli", "serve", "--host", "0.0.0.0", "--data", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 2 and "without API keys" in r.stderr
    k = subprocess.run(
        [sys.executable, "-m", "cadloc.service.cli", "keys", "create", "--scope", "read", "--data", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert k.returncode == 0 and k.stdout.startswith("cl_") and "shown once" in k.stderr
    import sqlite3

    rows = sqlite3.connect(tmp_path / "cadloc.sqlite3").execute("select hash, scope from api_keys").fetchall()
    assert rows and rows[0][1] == "read" and k.stdout.strip() not in rows[0][0]
