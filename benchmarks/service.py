"""Corrections per second and latency of the HTTP service on the Cranfield assembly, against the
same correction called in-process.

The real server (`cadloc serve` on a free loopback port, its own data directory, Cranfield preloaded)
takes POST /v1/assemblies/{id}/corrections from 16 concurrent clients for a bounded time; the
observations are the experiment's draws. The in-process baseline runs `correct` on the same draws in
this process. The ratio (service rate / in-process rate) is the service's overhead, and its absolute
targets are 300 corrections/s on 2 cores with p99 under 50 ms.

    .venv/bin/python benchmarks/service.py [--clients 16] [--seconds 20]
"""

from __future__ import annotations

import argparse
import json
import socket
import subprocess
import sys
import tempfile
import threading
import time

import httpx
import numpy as np

from cadloc.alignment.correction import correct
from cadloc.alignment.experiment import cranfield_assembly_doc, draw_observations
from cadloc.cad.cranfield import cranfield_features, cranfield_layout


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--clients", type=int, default=16)
    ap.add_argument("--seconds", type=float, default=20.0)
    args = ap.parse_args()
    instances, sequence = cranfield_layout()
    draws = draw_observations(instances, "plate_bottom", "table1", 7, 64)
    bodies = [{"poses": {n: o.pose.to_dict() for n, o in d.items()}} for d in draws]

    # in-process baseline
    features = cranfield_features()
    asm = cranfield_assembly_doc(instances, sequence)
    correct(asm, features, draws[0])
    t0, n = time.perf_counter(), 0
    while time.perf_counter() - t0 < min(args.seconds, 10.0):
        correct(asm, features, draws[n % len(draws)])
        n += 1
    inproc = n / (time.perf_counter() - t0)

    port = _port()
    data = tempfile.mkdtemp(prefix="cadloc-bench-")
    server = subprocess.Popen(
        [sys.executable, "-m", "cadloc.service.cli", "serve", "--port", str(port), "--data", data],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    base = f"http://127.0.0.1:{port}"
    try:
        for _ in range(600):
            try:
                if httpx.get(f"{base}/health", timeout=1).status_code == 200:
                    break
            except httpx.HTTPError:
                time.sleep(0.5)
        from sqlite3 import connect

        aid = (
            connect(f"{data}/cadloc.sqlite3").execute("select id from assemblies where name='cranfield'").fetchone()[0]
        )
        url = f"{base}/v1/assemblies/{aid}/corrections"
        latencies: list[float] = []
        errors = [0]
        stop = time.perf_counter() + args.seconds
        lock = threading.Lock()

        def client(k: int) -> None:
            with httpx.Client(timeout=60) as c:
                i = k
                while time.perf_counter() < stop:
                    t = time.perf_counter()
                    r = c.post(url, json=bodies[i % len(bodies)])
                    dt = time.perf_counter() - t
                    with lock:
                        if r.status_code == 200:
                            latencies.append(dt)
                        else:
                            errors[0] += 1
                    i += args.clients

        start = time.perf_counter()
        threads = [threading.Thread(target=client, args=(k,)) for k in range(args.clients)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        elapsed = time.perf_counter() - start
    finally:
        server.terminate()
        server.wait(timeout=30)
    rate = len(latencies) / elapsed
    lat = np.array(latencies) * 1e3
    print(f"Cranfield corrections, {args.clients} clients for {args.seconds:g} s on loopback")
    print(
        f"  service     {rate:8.2f} corrections/s   p50 {np.percentile(lat, 50):8.1f} ms   "
        f"p99 {np.percentile(lat, 99):8.1f} ms   errors {errors[0]}"
    )
    print(f"  in-process  {inproc:8.2f} corrections/s (one thread)")
    print(f"  ratio service / in-process {rate / inproc:.2f}; absolute targets: 300 corrections/s, p99 < 50 ms")
    print(
        json.dumps(
            {
                "benchmark": "service",
                "ours": rate,
                "baseline": inproc,
                "baseline_name": "the same correction in-process, one thread",
                "unit": "corrections/s",
                "ratio": rate / inproc,
                "target": 1.0,
            }
        )
    )


if __name__ == "__main__":
    main()
