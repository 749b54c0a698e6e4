"""Real servers for the socket tests: `cadloc serve` in a subprocess on a free loopback port."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx

from cadloc.service.keys import key_hash

WRITE_KEY = "cl_test_write_key"
READ_KEY = "cl_test_read_key"
KEYS = f"write:{key_hash(WRITE_KEY)},read:{key_hash(READ_KEY)}"
WRITE = {"Authorization": f"Bearer {WRITE_KEY}"}
READ = {"Authorization": f"Bearer {READ_KEY}"}


def descendants(pid: int) -> set[int]:
    """Every live process below `pid` (from /proc: the forkserver and the correction workers, say)."""
    parents: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        parents.setdefault(int(fields[1]), []).append(int(stat.parent.name))
    out: set[int] = set()
    todo = [pid]
    while todo:
        for child in parents.get(todo.pop(), []):
            if child not in out:
                out.add(child)
                todo.append(child)
    return out


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Server:
    """A `cadloc serve` process; `env` adds CADLOC_* settings. Use as a context manager."""

    def __init__(self, data: Path, keys: bool = True, preload: bool = False, **env: object) -> None:
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.data = data
        self.env = {**os.environ, "CADLOC_PRELOAD_CRANFIELD": "true" if preload else "false"}
        if keys:
            self.env["CADLOC_API_KEYS"] = KEYS
        self.env.update({f"CADLOC_{k.upper()}": str(v) for k, v in env.items()})
        self.log = data / f"server-{self.port}.log"
        self.proc: subprocess.Popen[bytes] | None = None

    def start(self) -> Server:
        self.data.mkdir(parents=True, exist_ok=True)
        with open(self.log, "wb") as log:
            self.proc = subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "cadloc.service.cli",
                    "serve",
                    "--port",
                    str(self.port),
                    "--data",
                    str(self.data),
                ],
                stdout=log,
                stderr=subprocess.STDOUT,
                env=self.env,
            )
        return self

    def wait(self, timeout: float = 240) -> Server:
        deadline = time.time() + timeout
        while True:
            try:
                if httpx.get(f"{self.url}/health", timeout=2).status_code == 200:
                    return self
            except httpx.HTTPError:
                pass
            assert self.proc is not None and self.proc.poll() is None, self.log.read_text()[-3000:]
            assert time.time() < deadline, "the server did not come up"
            time.sleep(0.2)

    def rss_mb(self) -> float:
        assert self.proc is not None
        with open(f"/proc/{self.proc.pid}/status") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024
        raise RuntimeError("no VmRSS")

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()

    def __enter__(self) -> Server:
        return self.start().wait()

    def __exit__(self, *exc: object) -> None:
        self.stop()
