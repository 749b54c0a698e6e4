"""The edge over a real socket: keys before bodies, limits while bodies stream, uploads streamed to
disk, and the hostile table: every malformed or absurd input a 4xx with a sentence, the connection
kept, the state unchanged."""

from __future__ import annotations

import base64
import http.client
import json
import socket
import struct
import threading
import zlib

import httpx
import pytest

from tests.alignment.builders import base_plate, collared_pin
from tests.cad.builders import to_step

from .servers import READ, WRITE, Server

BIG_INT = "1" + "0" * 400
HUGE_INT = "1" + "0" * 5000  # beyond what Python's int parser takes (4300 digits)
IMU = {"t": 1.0, "type": "imu", "gyro": [0, 0, 0], "accel": [0, 0, 9.81]}
ROBOT = {"id": "agv", "wheel_radius": 0.05, "wheel_base": 0.4, "ticks_per_rev": 1024}


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    with Server(
        tmp_path_factory.mktemp("edge"),
        max_json_bytes=1_000_000,
        max_upload_bytes=2_000_000,
        max_request_bytes=6_000_000,
    ) as s:
        yield s


@pytest.fixture(scope="module")
def world(server, tmp_path_factory):
    """A robot with a few measurements and an assembly of a plate and a pin, made over HTTP."""
    d = tmp_path_factory.mktemp("steps")
    files = [
        ("files", ("plate.step", to_step(d, base_plate(round_holes=[(-30, 0)]), name="plate").read_bytes())),
        ("files", ("pin.step", to_step(d, collared_pin(), name="pin").read_bytes())),
    ]
    with httpx.Client(base_url=server.url, headers=WRITE, timeout=120) as c:
        r = c.post("/v1/parts", files=files)
        assert r.status_code == 201, r.text
        ids = {p["name"]: p["id"] for p in r.json()["parts"]}
        doc = {"name": "pins", "parts": {"plate": ids["plate"], "a": ids["pin"]}, "base": "plate"}
        r = c.post("/v1/assemblies", json={**doc, "sequence": [{"part": "a", "onto": "plate"}]})
        assert r.status_code == 201, r.text
        aid = r.json()["id"]
        assert c.post("/v1/robots", json=ROBOT).status_code == 201
        batch = [{**IMU, "t": 1.0 + 0.01 * k} for k in range(20)]
        assert c.post("/v1/robots/agv/measurements", json={"measurements": batch}).status_code == 200
        return {"assembly": aid, "parts": ids}


def _raw(server: Server, method: str, path: str, headers: dict[str, str], body: bytes = b"") -> tuple[int, dict, bytes]:
    """One request on a raw socket; the server's answer (it may answer before the body is sent)."""
    with socket.create_connection(("127.0.0.1", server.port), timeout=20) as s:
        head = f"{method} {path} HTTP/1.1\r\nHost: x\r\n" + "".join(f"{k}: {v}\r\n" for k, v in headers.items())
        s.sendall(head.encode() + b"\r\n" + body)
        f = s.makefile("rb")
        status = int(f.readline().split()[1])
        hdrs = {}
        while (line := f.readline().strip()) != b"":
            k, _, v = line.decode().partition(":")
            hdrs[k.lower()] = v.strip()
        return status, hdrs, f.read(int(hdrs.get("content-length", 0)))


def test_the_key_is_checked_before_the_body_is_read(server):
    """A 1 GB upload without a key: declared, barely sent, answered 401 at once (no body is awaited)."""
    before = server.rss_mb()
    status, hdrs, body = _raw(
        server,
        "POST",
        "/v1/parts",
        {"Content-Type": "multipart/form-data; boundary=x", "Content-Length": str(1 << 30)},
        b"--x\r\n",
    )
    assert status == 401 and "API key" in json.loads(body)["detail"] and hdrs["www-authenticate"] == "Bearer"
    # chunked JSON without a key, and with a read key on a write endpoint
    status, _, _ = _raw(
        server, "POST", "/v1/robots", {"Transfer-Encoding": "chunked", "Content-Type": "application/json"}, b"10\r\n"
    )
    assert status == 401
    status, _, body = _raw(server, "POST", "/v1/robots", {**READ, "Content-Length": "999999999"}, b"{")
    assert status == 403 and "only read" in json.loads(body)["detail"]
    assert server.rss_mb() - before < 20
    assert not list((server.data / "blobs" / "staging").iterdir())


@pytest.mark.parametrize(
    "ctype", ["application/json", "APPLICATION/JSON", "application/merge-patch+json", "text/plain", None]
)
@pytest.mark.parametrize("chunked", [False, True])
def test_json_limits_hold_for_any_content_type_chunked_or_not(server, ctype, chunked):
    body = json.dumps({"measurements": [IMU] * 20000}).encode()  # about 1.4 MB, over the 1 MB limit
    headers = {"Content-Type": ctype} if ctype else {}

    def chunks():
        for i in range(0, len(body), 65536):
            yield body[i : i + 65536]

    with httpx.Client(base_url=server.url, headers=WRITE, timeout=30) as c:
        r = c.post("/v1/robots/agv/measurements", content=chunks() if chunked else body, headers=headers)
    assert r.status_code == 413 and "1000000 byte limit" in r.json()["detail"], r.text


def test_uploads_stream_to_disk_and_stop_at_the_limit(server, world):
    """An authenticated 5 MB file against a 2 MB per-file limit: refused as it crosses the limit, nothing
    kept; a 20 MB multipart body against the 6 MB request limit: refused when it is crossed."""
    blobs = sorted(p.name for p in (server.data / "blobs").iterdir())
    before = server.rss_mb()
    for size in (5_000_000, 20_000_000):

        def body(n=size):
            yield b'--b\r\nContent-Disposition: form-data; name="files"; filename="big.step"\r\n\r\nISO-10303-21;\n'
            chunk = b"x" * 65536
            for _ in range(n // len(chunk)):
                yield chunk
            yield b"\r\n--b--\r\n"

        try:
            r = httpx.post(
                f"{server.url}/v1/parts",
                content=body(),
                headers={**WRITE, "Content-Type": "multipart/form-data; boundary=b"},
                timeout=60,
            )
            assert r.status_code == 413 and "limit" in r.json()["detail"], r.text
        except httpx.WriteError:  # the server answered and closed before all was sent: also right
            pass
    assert server.rss_mb() - before < 40
    assert sorted(p.name for p in (server.data / "blobs").iterdir()) == blobs
    assert not list((server.data / "blobs" / "staging").iterdir())


def _png_header(w: int, h: int) -> str:
    """A PNG that claims w x h pixels (its data is not there: the header is what is checked)."""
    ihdr = struct.pack(">IIBBBBB", w, h, 8, 0, 0, 0, 0)
    chunk = struct.pack(">I", len(ihdr)) + b"IHDR" + ihdr + struct.pack(">I", zlib.crc32(b"IHDR" + ihdr))
    end = struct.pack(">I", 0) + b"IEND" + struct.pack(">I", zlib.crc32(b"IEND"))
    return base64.b64encode(b"\x89PNG\r\n\x1a\n" + chunk + end).decode()


def _hostile(world) -> list[tuple[str, str, object, int, str]]:
    """(method, path, body: a JSON-able value or raw bytes, status, words in the detail)."""
    aid = world["assembly"]
    pose = {"position": [0, 0, 0], "orientation": [0, 0, 0, 1]}
    asm = {"name": "x", "parts": {"plate": world["parts"]["plate"]}, "base": "plate", "sequence": []}
    corr = f"/v1/assemblies/{aid}/corrections"
    meas = "/v1/robots/agv/measurements"
    return [
        (
            "POST",
            meas,
            f'{{"measurements": [{{"t": {BIG_INT}, "type": "imu", "gyro": [0,0,0], "accel": [0,0,9.8]}}]}}'.encode(),
            422,
            "line 1: measurements[0].t",
        ),
        (
            "POST",
            meas,
            f'{{"measurements": [{{"t": 2, "type": "wheel_ticks", "left": {BIG_INT}, "right": 0}}]}}'.encode(),
            422,
            "left",
        ),
        ("POST", meas, f'{{"measurements": [{{"t": {HUGE_INT}, "type": "imu"}}]}}'.encode(), 422, "not valid JSON"),
        ("POST", meas, {"measurements": [{**IMU, "t": "abc"}]}, 422, "t: Input should be a valid number"),
        ("POST", meas, {"measurements": [{**IMU, "t": 1e308}]}, 422, "less than or equal to 10000000000"),
        ("POST", meas, {"measurements": [{**IMU, "t": 1e6}]}, 422, "3600 s limit (max_time_jump)"),
        ("POST", meas, {"measurements": [{**IMU, "t": 2.0, "gyro": [1e308, 0, 0]}]}, 422, "gyro"),
        ("POST", meas, {"measurements": [{**IMU, "t": 0.5}]}, 422, "older"),
        ("POST", meas, {"measurements": [{**IMU, "t": 3.0}, {**IMU, "t": 2.5}]}, 422, "time order"),
        ("POST", meas, {"measurements": [{"t": 2.0, "type": "warp"}]}, 422, "line 1"),
        (
            "POST",
            meas,
            {"measurements": [{"t": 2.0, "type": "pose_fix", "x": 0, "y": 0, "yaw": 0, "covariance": [[1, 0], [0]]}]},
            422,
            "covariance",
        ),
        (
            "POST",
            meas,
            {"measurements": [{"t": 2.0, "type": "pose_fix", "x": 0, "y": 0, "yaw": 0, "covariance": [["a"] * 3] * 3}]},
            422,
            "covariance",
        ),
        (
            "POST",
            meas,
            {
                "measurements": [
                    {"t": 2.0, "type": "pose_fix", "x": 0, "y": 0, "yaw": 0, "covariance": [[1e308] * 3] * 3}
                ]
            },
            422,
            "covariance",
        ),
        (
            "POST",
            meas,
            {"measurements": [{"t": 2.0, "type": "marker", "marker_id": 7, "x": 0, "y": 0, "yaw": 0}]},
            422,
            "marker",
        ),
        ("POST", meas, {"measurements": []}, 422, "measurements"),
        ("POST", meas, [1, 2], 422, "the body"),
        ("POST", meas, b"{not json", 422, "not valid JSON"),
        ("POST", meas, b"[" * 100_000 + b"]" * 100_000, 422, "JSON"),
        (
            "POST",
            "/v1/robots",
            {**ROBOT, "id": "b1", "wheel_radius": 1e300},
            422,
            "wheel_radius",
        ),
        (
            "POST",
            "/v1/robots",
            f'{{"id": "b2", "wheel_radius": {BIG_INT}, "wheel_base": 0.4, "ticks_per_rev": 10}}'.encode(),
            422,
            "wheel_radius",
        ),
        ("POST", "/v1/robots", {**ROBOT, "id": "a/b"}, 422, "id"),
        ("POST", "/v1/robots", {**ROBOT, "id": "a b"}, 422, "id"),
        ("POST", "/v1/robots", {**ROBOT, "id": "b3", "sensors": "abc"}, 422, "sensors"),
        ("POST", "/v1/robots", {**ROBOT, "id": "b4", "markers": [1, 2]}, 422, "markers"),
        ("POST", "/v1/robots", {**ROBOT, "id": "b5", "initial_covariance": [[1, 2], [3]]}, 422, "initial_covariance"),
        (
            "POST",
            "/v1/robots",
            {**ROBOT, "id": "b6", "map": {"image": _png_header(12000, 12000), "resolution": 0.05}},
            422,
            "max_map_pixels",
        ),
        (
            "POST",
            "/v1/robots",
            {**ROBOT, "id": "b7", "map": {"image": "bm90IGFuIGltYWdl", "resolution": 0.05}},
            422,
            "PGM or PNG",
        ),
        ("POST", "/v1/robots", ROBOT, 409, "exists already"),
        (
            "POST",
            "/v1/rf/localize",
            (
                f'{{"receiver": [{BIG_INT}, 0], "los_bearing": 0, '
                '"paths": [{"bearing": 1, "delay": 1e-9}], "reflectors": []}'
            ).encode(),
            422,
            "receiver",
        ),
        (
            "POST",
            "/v1/rf/localize",
            {"receiver": [0, 0], "los_bearing": 0, "paths": [], "reflectors": []},
            422,
            "paths",
        ),
        ("POST", "/v1/assemblies", {**asm, "base": ["a"]}, 422, "base"),
        ("POST", "/v1/assemblies", {**asm, "gravity": ["a", "b", "c"]}, 422, "gravity"),
        ("POST", "/v1/assemblies", {**asm, "gravity": [1e308, 1e308, 1e308]}, 422, "gravity"),
        ("POST", "/v1/assemblies", {**asm, "gravity": [0, 0, 0]}, 422, "norm between 0.1 and 100"),
        ("POST", "/v1/assemblies", {**asm, "parts": {"plate": "a/b"}}, 422, "parts.plate"),
        ("POST", "/v1/assemblies", {**asm, "parts": {"plate": "nope"}}, 422, "has not been uploaded"),
        ("POST", "/v1/assemblies", {**asm, "sequence": [{"part": "plate", "onto": "plate"}]}, 422, "base"),
        ("POST", corr, {"poses": {"a": {"pose": pose, "stamp": "abc"}}}, 422, "stamp"),
        ("POST", corr, {"poses": {"a": {"pose": pose, "covariance": [[1, 2], [3]]}}}, 422, "covariance"),
        ("POST", corr, {"poses": {"a": {"pose": pose, "covariance": [[1e308] * 6] * 6}}}, 422, "covariance"),
        (
            "POST",
            corr,
            {"poses": {"a": {"position": [float("nan"), 0, 0], "orientation": [0, 0, 0, 1]}}},
            422,
            "finite",
        ),
        ("POST", corr, {"poses": {"a": {"position": [0, 0, 0], "orientation": [0, 0, 0, 2]}}}, 422, "orientation"),
        ("POST", corr, {"poses": {"ghost": pose}}, 422, "ghost"),
        ("POST", corr, [{"poses": {"a": pose}}] * 101, 413, "101 observations"),
        ("POST", "/v1/assemblies/nope/corrections", {"poses": {"a": pose}}, 404, "no assembly"),
        ("GET", "/v1/parts/a%2Fb", None, 404, "no endpoint"),
        ("GET", "/v1/parts/a%20b", None, 422, "part_id"),
        ("GET", "/v1/parts?after=zzz", None, 422, "cursor"),
        ("GET", "/v1/parts?nmae=x", None, 422, "Unknown query parameter 'nmae'"),
        ("GET", "/v1/assemblies?name=a&name=b", None, 422, "given 2 times"),
        ("GET", "/v1/robots/ghost/pose", None, 404, "no robot"),
        ("GET", "/v1/robots/agv/trajectory?limit=0", None, 422, "limit"),
        (
            "POST",
            "/v1/parts",
            b'--x\r\nContent-Disposition: form-data; name="files"; filename="e.step"\r\n\r\n\r\n--x--\r\n',
            422,
            "empty",
        ),
        (
            "POST",
            "/v1/parts",
            b'--x\r\nContent-Disposition: form-data; name="files"; filename="r.step"\r\n\r\n\x00\xff\x00\r\n--x--\r\n',
            422,
            "not a STEP file",
        ),
        (
            "POST",
            "/v1/parts",
            b'--x\r\nContent-Disposition: form-data; name="other"\r\n\r\nhello\r\n--x--\r\n',
            422,
            "no 'files'",
        ),
        ("POST", "/v1/batches", b"no multipart here", 422, "multipart"),
        ("DELETE", "/v1/robots/ghost", None, 404, "no robot"),
    ]


def test_the_hostile_table_is_4xx_with_a_sentence_and_the_connection_kept(server, world, record_property):
    pose_before = httpx.get(f"{server.url}/v1/robots/agv/pose", headers=READ).json()
    conn = http.client.HTTPConnection("127.0.0.1", server.port, timeout=60)
    conn.connect()
    sock = conn.sock
    results = []
    for method, path, body, status, words in _hostile(world):
        raw = body if isinstance(body, bytes) else None if body is None else json.dumps(body).encode()
        ctype = "multipart/form-data; boundary=x" if path in ("/v1/parts", "/v1/batches") else "application/json"
        headers = {**WRITE, **({"Content-Type": ctype} if raw is not None else {})}
        conn.request(method, path, body=raw, headers=headers)
        r = conn.getresponse()
        text = r.read().decode()
        detail = json.loads(text)["detail"]
        results.append((method, path, r.status, detail))
        assert r.status == status and words in detail, (method, path, r.status, text[:400])
        assert isinstance(detail, str) and detail.endswith((".", ")")) or ":" in detail, detail
        assert conn.sock is sock and r.getheader("connection") != "close", (method, path, "connection closed")
    conn.close()
    record_property("hostile", results)
    # nothing stored moved: the robot's pose and count are as before, no robot was made
    with httpx.Client(base_url=server.url, headers=READ) as c:
        assert c.get("/v1/robots/agv/pose").json() == pose_before
        assert c.get("/v1/robots/agv").json()["measurements"] == 20
        assert [r["id"] for r in c.get("/v1/robots").json()["items"]] == ["agv"]
        assert c.get("/health").status_code == 200


def test_concurrent_creation_of_one_id_is_one_201_and_one_409(server):
    for k in range(4):
        doc = {**ROBOT, "id": f"race-{k}"}
        got: list[int] = []
        barrier = threading.Barrier(2)

        def post(doc=doc, got=got, barrier=barrier):
            barrier.wait()
            got.append(httpx.post(f"{server.url}/v1/robots", json=doc, headers=WRITE, timeout=30).status_code)

        threads = [threading.Thread(target=post) for _ in range(2)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert sorted(got) == [201, 409], got
