"""The HTTP service under load, against the same work in-process, on loopback.

Parts (each a real `cadloc serve` on a free port with its own data directory):

- corrections: 16 closed-loop clients post Cranfield corrections (the experiment's draws) for a bounded
  time while a probe asks /health 20 times a second; corrections/s, their p50/p99, and /health p50/p99.
  Every request carries a new observation, as a cell sends them (`--distinct N` cycles through N
  instead: a repeated observation meets the collision verdicts of its poses cached, and costs less).
  The in-process baseline runs `correct` on new draws of its own in this process.
- upload: the server's memory before and after a 1 GB multipart upload without a key (refused before
  its body is read).
- restart: the time of the first pose after a restart with 10k, 50k and 150k stored measurements (from
  the newest snapshot and the tail), against a replay of all of them (snapshots ignored).
- robots: measurements/s of one robot fed alone, and of each of two robots fed at once.

    .venv/bin/python benchmarks/service.py [--clients 16] [--seconds 20] [--parts corrections,upload,restart,robots]
        [--distinct 0]

The last line is the contract's JSON object for the corrections (ratio: service rate / in-process rate).
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from cadloc.service.keys import key_hash

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the test helpers
from tests.service.servers import descendants  # noqa: E402

KEY = "cl_bench_write_key"
AUTH = {"Authorization": f"Bearer {KEY}"}


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Server:
    def __init__(self, data: str, preload: bool = False, **env: Any) -> None:
        self.data = data
        self.port = _port()
        self.url = f"http://127.0.0.1:{self.port}"
        e = {
            **os.environ,
            "CADLOC_PRELOAD_CRANFIELD": str(preload).lower(),
            "CADLOC_API_KEYS": f"write:{key_hash(KEY)}",
        }
        e.update({f"CADLOC_{k.upper()}": str(v) for k, v in env.items()})
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "cadloc.service.cli", "serve", "--port", str(self.port), "--data", data],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            env=e,
        )
        for _ in range(1200):
            try:
                if httpx.get(f"{self.url}/health", timeout=1).status_code == 200:
                    return
            except httpx.HTTPError:
                pass
            if self.proc.poll() is not None:
                raise RuntimeError("the server stopped")
            time.sleep(0.25)
        raise RuntimeError("the server did not come up")

    def rss_mb(self) -> float:
        with open(f"/proc/{self.proc.pid}/status") as fh:
            return next(int(line.split()[1]) / 1024 for line in fh if line.startswith("VmRSS:"))

    def stop(self) -> None:
        self.proc.terminate()
        self.proc.wait(timeout=60)


def _cpu(pid: int) -> float:
    """CPU seconds (user + system) a live process has used so far; 0 if it is gone."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            fields = fh.read().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def cpu_split(pid: int) -> tuple[float, float]:
    """CPU seconds so far of the server process itself, and of its live descendants (the workers)."""
    return _cpu(pid), sum(_cpu(c) for c in descendants(pid))


def worker_overhead(
    data: str, aid: str, warm: list[dict[str, Any]], fresh: list[dict[str, Any]], rounds: int = 3
) -> dict[str, float]:
    """CPU ms per correction in this process, on the server's database after it stopped: the bare
    correction with the worker's plan (`correct_planned` on parsed poses) against the worker's whole job
    (`correct_and_store`: parse, correct, validate and encode, store), alternated draw by draw: on the
    `fresh` bodies (each used once, alternately by one and the other) when given, else `rounds` times
    over the `warm` ones (repeated observations)."""
    from cadloc.alignment.model import parse_poses
    from cadloc.alignment.plan import correct_planned
    from cadloc.service import workers

    url = f"sqlite:///{data}/cadloc.sqlite3"
    plan = workers.load_plan(url, aid)
    job = getattr(workers, "correct_and_store", None) or workers.correct_job  # the older service: no store
    for b in warm:  # the tables this worker would meet, compiled before the timing
        correct_planned(plan, parse_poses(b, plan.assembly))
    pairs = list(zip(fresh[::2], fresh[1::2], strict=False)) if fresh else [(b, b) for b in warm] * rounds
    bare = whole = 0.0
    for a, b in pairs:
        t = time.process_time()
        correct_planned(plan, parse_poses(a, plan.assembly))
        bare += time.process_time() - t
        t = time.process_time()
        job(url, aid, [b])
        whole += time.process_time() - t
    return {"bare_ms": bare / len(pairs) * 1e3, "job_ms": whole / len(pairs) * 1e3}


def pct(xs: list[float], q: float) -> float:
    return float(np.percentile(np.array(xs) * 1e3, q)) if xs else float("nan")


def corrections(clients: int, seconds: float, distinct: int = 0) -> dict[str, float]:
    """`distinct`: cycle through this many observations; 0 (the default), every request a new one, as a
    cell sends them (a repeated observation meets the verdicts of its poses cached)."""
    from cadloc.alignment.correction import correct
    from cadloc.alignment.experiment import cranfield_assembly_doc, draw_observations
    from cadloc.cad.cranfield import cranfield_features, cranfield_layout

    instances, sequence = cranfield_layout()
    # enough new ones for 300 corrections/s (the service's) and the in-process run, never repeated
    count = distinct or int(300 * seconds) + 64
    draws = draw_observations(instances, "plate_bottom", "table1", 7, count)
    bodies = [{"poses": {n: o.pose.to_dict() for n, o in d.items()}} for d in draws]
    local = draws if distinct else draw_observations(instances, "plate_bottom", "table1", 8, count)
    features = cranfield_features()
    asm = cranfield_assembly_doc(instances, sequence)
    correct(asm, features, local[0])
    t0, c0, n = time.perf_counter(), time.process_time(), 0
    while time.perf_counter() - t0 < min(seconds, 10.0):
        correct(asm, features, local[1 + n % (len(local) - 1)])
        n += 1
    inproc = n / (time.perf_counter() - t0)
    inproc_cpu = (time.process_time() - c0) / n

    server = Server(tempfile.mkdtemp(prefix="cadloc-bench-"), preload=True)
    aid = ""
    try:
        aid = httpx.get(f"{server.url}/v1/assemblies", params={"name": "cranfield"}, headers=AUTH).json()["items"][0][
            "id"
        ]
        url = f"{server.url}/v1/assemblies/{aid}/corrections"
        deadline = time.perf_counter() + 120
        while time.perf_counter() < deadline:  # a server that starts its workers ahead: until they are up
            pool = httpx.get(f"{server.url}/ready", timeout=10).json()["correction_pool"]
            if pool.get("processes", pool["workers"]) >= pool["workers"]:
                break
            time.sleep(0.25)
        httpx.post(url, json=bodies[0], headers=AUTH, timeout=120)  # the workers read the assembly once
        latencies: list[float] = []
        health: list[float] = []
        errors = [0]
        stop = time.perf_counter() + seconds
        lock = threading.Lock()
        sent = itertools.count(1)  # the next body (the first one was sent above)

        def client(k: int) -> None:
            with httpx.Client(timeout=300, headers=AUTH) as c:
                while time.perf_counter() < stop:
                    i = next(sent)
                    t = time.perf_counter()
                    r = c.post(url, json=bodies[i % len(bodies)])
                    dt = time.perf_counter() - t
                    with lock:
                        if r.status_code == 200:
                            latencies.append(dt)
                        else:
                            errors[0] += 1

        def probe() -> None:
            with httpx.Client(timeout=30) as c:
                time.sleep(1.0)  # let the clients start
                while time.perf_counter() < stop:
                    t = time.perf_counter()
                    c.get(f"{server.url}/health")
                    health.append(time.perf_counter() - t)
                    time.sleep(0.05)

        start = time.perf_counter()
        cpu0 = cpu_split(server.proc.pid)
        threads = [threading.Thread(target=client, args=(k,)) for k in range(clients)]
        threads.append(threading.Thread(target=probe))
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        elapsed = time.perf_counter() - start
        cpu1 = cpu_split(server.proc.pid)
    finally:
        server.stop()
    sent_total = next(sent) - 1
    worker = worker_overhead(server.data, aid, bodies[:64], [] if distinct else bodies[-384:])
    rate = len(latencies) / elapsed
    done = max(1, len(latencies) + errors[0])
    server_cpu = (cpu1[0] - cpu0[0]) / done
    worker_cpu = (cpu1[1] - cpu0[1]) / done
    print(f"Cranfield corrections, {clients} closed-loop clients for {seconds:g} s on loopback")
    if distinct:
        print(
            f"  {distinct} observations, cycled: {sent_total} requests,"
            f" each observation about {sent_total / distinct:.0f} times"
        )
    else:
        print(
            f"  every observation new ({sent_total} requests, {count} drawn{'; cycled' if sent_total > count else ''})"
        )
    print(
        f"  service     {rate:8.2f} corrections/s   p50 {pct(latencies, 50):9.1f} ms   p99 {pct(latencies, 99):9.1f} ms"
        f"   errors {errors[0]}"
    )
    print(f"  in-process  {inproc:8.2f} corrections/s (one thread), {inproc_cpu * 1e3:.1f} ms CPU each")
    print(
        f"  service CPU per correction: server process {server_cpu * 1e3:.1f} ms, workers {worker_cpu * 1e3:.1f} ms;"
        f" overhead over in-process {(server_cpu + worker_cpu - inproc_cpu) * 1e3:.1f} ms"
    )
    print(
        f"  in a worker, per correction (CPU, this process): correction {worker['bare_ms']:.1f} ms, the whole job"
        f" {worker['job_ms']:.1f} ms (parse, encode, store: {worker['job_ms'] - worker['bare_ms']:.2f} ms)"
    )
    print(
        f"  /health under that load: p50 {pct(health, 50):.1f} ms, p99 {pct(health, 99):.1f} ms ({len(health)} probes)"
    )
    return {
        "rate": rate,
        "inproc": inproc,
        "p50": pct(latencies, 50),
        "p99": pct(latencies, 99),
        "health_p50": pct(health, 50),
        "health_p99": pct(health, 99),
        "server_cpu_ms": server_cpu * 1e3,
        "worker_cpu_ms": worker_cpu * 1e3,
        "inproc_cpu_ms": inproc_cpu * 1e3,
        "overhead_cpu_ms": (server_cpu + worker_cpu - inproc_cpu) * 1e3,
        "worker_job_overhead_ms": worker["job_ms"] - worker["bare_ms"],
    }


def upload() -> None:
    server = Server(tempfile.mkdtemp(prefix="cadloc-bench-"))
    try:
        before = server.rss_mb()
        sent = [0]

        head = b'--b\r\nContent-Disposition: form-data; name="files"; filename="big.step"\r\n\r\n'
        tail = b"\r\n--b--\r\n"

        def body():
            yield head
            chunk = b"x" * (1 << 20)
            for _ in range(1024):
                sent[0] += len(chunk)
                yield chunk
            yield tail

        t = time.perf_counter()
        try:
            r = httpx.post(
                f"{server.url}/v1/parts",
                content=body(),
                headers={
                    "Content-Type": "multipart/form-data; boundary=b",
                    "Content-Length": str((1 << 30) + len(head) + len(tail)),
                },
                timeout=120,
            )
            status = str(r.status_code)
        except httpx.HTTPError as exc:
            status = f"closed ({type(exc).__name__})"
        dt = time.perf_counter() - t
        time.sleep(0.5)
        after = server.rss_mb()
    finally:
        server.stop()
    print("A 1 GB multipart upload without a key")
    print(f"  answer {status} after {dt * 1e3:.0f} ms; the client had written {sent[0] / 2**20:.0f} MiB")
    print(f"  server memory: {before:.0f} MB before, {after:.0f} MB after")


def restart(sizes: list[int]) -> None:
    from cadloc.robot.simulate import SimConfig, simulate
    from cadloc.service.settings import Settings
    from cadloc.service.storage import Store
    from cadloc.service.storage import robots as robot_store

    print("First pose after a restart, against stored measurements")
    print(f"  {'stored':>8} {'from snapshot':>14} {'full replay':>12}")
    config, log, _ = simulate(1, SimConfig(duration=700))  # about 150k measurements at 100+20+2 Hz
    cfg = {k: v for k, v in config.items() if k != "type"}
    for n in sizes:
        data = tempfile.mkdtemp(prefix="cadloc-bench-")
        store = Store(Settings(data_dir=Path(data), preload_cranfield=False))
        store.robots.create({**cfg, "id": "r"})
        for k in range(0, n, 5000):
            store.robots.add_measurements("r", log[k : min(k + 5000, n)])
        store.engine.dispose()
        times = {}
        for mode in ("snapshot", "replay"):
            if mode == "replay":  # other code's snapshot is ignored: everything is replayed
                from sqlalchemy import create_engine, text

                e = create_engine(f"sqlite:///{data}/cadloc.sqlite3")
                with e.begin() as c:
                    c.execute(text("update robot_snapshots set code_version = 'other'"))
                e.dispose()
            server = Server(data)
            try:
                t = time.perf_counter()
                r = httpx.get(f"{server.url}/v1/robots/r/pose", headers=AUTH, timeout=600)
                times[mode] = time.perf_counter() - t
                assert r.status_code == 200, r.text
            finally:
                server.stop()
        print(f"  {n:>8} {times['snapshot'] * 1e3:11.0f} ms {times['replay'] * 1e3:9.0f} ms")
    del robot_store


def robots(seconds: float) -> None:
    from cadloc.robot.simulate import SimConfig, simulate

    config, log, _ = simulate(4, SimConfig(duration=400))
    cfg = {k: v for k, v in config.items() if k != "type"}
    batches = [log[k : k + 100] for k in range(0, len(log), 100)]
    server = Server(tempfile.mkdtemp(prefix="cadloc-bench-"))

    def feed(rid: str, out: dict[str, float]) -> None:
        with httpx.Client(base_url=server.url, headers=AUTH, timeout=120) as c:
            c.post("/v1/robots", json={**cfg, "id": rid})
            n, t0 = 0, time.perf_counter()
            for b in batches:
                if time.perf_counter() - t0 > seconds:
                    break
                r = c.post(f"/v1/robots/{rid}/measurements", json={"measurements": b})
                assert r.status_code == 200, r.text
                n += len(b)
            out[rid] = n / (time.perf_counter() - t0)

    try:
        alone: dict[str, float] = {}
        feed("alone", alone)
        both: dict[str, float] = {}
        threads = [threading.Thread(target=feed, args=(rid, both)) for rid in ("a", "b")]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    finally:
        server.stop()
    print(f"Robots fed over HTTP, batches of 100, {seconds:g} s each")
    print(f"  one robot alone:      {alone['alone']:8.0f} measurements/s")
    print(
        f"  two robots at once:   {both['a']:8.0f} and {both['b']:.0f} measurements/s (sum {both['a'] + both['b']:.0f})"
    )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--clients", type=int, default=16)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--parts", default="corrections,upload,restart,robots")
    ap.add_argument("--sizes", default="10000,50000,150000")
    ap.add_argument(
        "--distinct",
        type=int,
        default=0,
        help="corrections: cycle through this many observations (0: every request a new one, as a cell sends)",
    )
    args = ap.parse_args()
    parts = set(args.parts.split(","))
    print(f"load average before: {os.getloadavg()[0]:.2f}")
    if "upload" in parts:
        upload()
    if "restart" in parts:
        restart([int(x) for x in args.sizes.split(",")])
    if "robots" in parts:
        robots(min(args.seconds, 15.0))
    got = corrections(args.clients, args.seconds, args.distinct) if "corrections" in parts else None
    if got is None:
        return
    print(
        json.dumps(
            {
                "benchmark": "service",
                "ours": got["rate"],
                "baseline": got["inproc"],
                "baseline_name": "the same correction in-process, one thread",
                "unit": "corrections/s",
                "ratio": got["rate"] / got["inproc"],
                "target": 1.0,
                "p50_ms": got["p50"],
                "p99_ms": got["p99"],
                "health_p50_ms": got["health_p50"],
                "health_p99_ms": got["health_p99"],
                "server_cpu_ms": got["server_cpu_ms"],
                "worker_cpu_ms": got["worker_cpu_ms"],
                "inproc_cpu_ms": got["inproc_cpu_ms"],
                "overhead_cpu_ms": got["overhead_cpu_ms"],
                "worker_job_overhead_ms": got["worker_job_overhead_ms"],
                "distinct_observations": args.distinct or "all",
            }
        )
    )


if __name__ == "__main__":
    main()
