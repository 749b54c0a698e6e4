"""The viewer in a real browser: Debian's chromium driven by playwright (headless, WebGL through
SwiftShader), against the service over a socket on loopback, with the preloaded Cranfield assembly, an
API key, two corrections and an experiment run through the service. One server and one browser for
the module. A screenshot is saved as a test artefact (CADLOC_TEST_ARTEFACTS, default build/test-artefacts).

Also here, on the same server: scene.glb read back with trimesh against the Correction, to 1e-9.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import socket
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from cadloc.cad.model import Pose
from tests.service.test_scenes import glb_json, load, local

CHROMIUM = Path("/usr/bin/chromium")
KEY = "cl_browser-test-key"
ROOT = Path(__file__).resolve().parents[2]
ARTEFACTS = Path(os.environ.get("CADLOC_TEST_ARTEFACTS", ROOT / "build" / "test-artefacts"))
BACKGROUND = np.array([0xEE, 0xF1, 0xF5])
CHROMIUM_ARGS = [
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--no-sandbox",  # as root
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--disable-quic",
]


def _need(what: str) -> None:
    """A missing browser fails in CI (where the bootstrap installs it) and skips elsewhere."""
    if os.environ.get("CI"):
        pytest.fail(f"{what} is missing; the bootstrap installs it in CI")
    pytest.skip(f"{what} is missing")


@pytest.fixture(scope="module")
def sync_playwright():
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        _need("playwright (pip)")
    if not CHROMIUM.exists():
        _need(f"{CHROMIUM} (apt-get install chromium)")
    return sync_playwright


class Server:
    """The app under uvicorn in a thread, on a free loopback port."""

    def __init__(self, app) -> None:
        import uvicorn

        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            self.port = s.getsockname()[1]
        self.base = f"http://127.0.0.1:{self.port}"
        self.app = app
        self.server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=self.port, log_level="warning"))
        self.thread = threading.Thread(target=self.server.run, daemon=True)
        self.thread.start()
        deadline = time.time() + 60
        while not self.server.started:
            assert self.thread.is_alive() and time.time() < deadline, "the server did not start"
            time.sleep(0.05)

    def call(self, method: str, path: str, body=None, raw: bool = False):
        data = None if body is None else json.dumps(body).encode()
        req = urllib.request.Request(self.base + path, data=data, method=method)
        req.add_header("Authorization", f"Bearer {KEY}")
        if data is not None:
            req.add_header("Content-Type", "application/json")
        with urllib.request.urlopen(req, timeout=120) as r:
            payload = r.read()
        return payload if raw else json.loads(payload)

    def stop(self) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=30)


@pytest.fixture(scope="module")
def server(tmp_path_factory, sync_playwright):
    from cadloc.service.app import create_app
    from cadloc.service.settings import Settings

    spec = f"write:{hashlib.sha256(KEY.encode()).hexdigest()}"
    app = create_app(Settings(data_dir=tmp_path_factory.mktemp("viewer-data"), api_keys=spec))
    srv = Server(app)
    yield srv
    runner = getattr(app.state, "experiments", None)
    if runner is not None:
        runner.shutdown()
    srv.stop()


@pytest.fixture(scope="module")
def cranfield(server):
    """Two corrections of the preloaded assembly (seeded noisy observations) and an experiment job."""
    from cadloc.alignment.experiment import draw_observations
    from cadloc.cad.cranfield import cranfield_layout

    aid = server.app.state.cranfield["id"]
    instances, _ = cranfield_layout()
    out = {"id": aid, "corrections": []}
    out["experiment"] = server.call("POST", "/v1/experiments", {"runs": 2, "seed": 1})["id"]
    for seed in (3, 4):
        obs = draw_observations(instances, "plate_bottom", "table1", seed, 1)[0]
        poses = {"poses": {n: o.pose.to_dict() for n, o in obs.items()}}
        result = server.call("POST", f"/v1/assemblies/{aid}/corrections", poses)
        out["corrections"].append({"poses": poses, "result": result})
    history = server.call("GET", f"/v1/assemblies/{aid}/corrections")
    items = history.get("corrections", history.get("items"))
    for c, item in zip(out["corrections"], reversed(items[:2]), strict=True):  # the history is newest first
        assert item["result"] == c["result"]
        c["id"] = str(c["result"].get("id", item["id"]))
    return out


@pytest.fixture(scope="module")
def page(sync_playwright, server):
    pw = sync_playwright().start()
    browser = pw.chromium.launch(executable_path=str(CHROMIUM), headless=True, args=CHROMIUM_ARGS)
    context = browser.new_context(viewport={"width": 1400, "height": 850})
    pg = context.new_page()
    pg.requests = []
    pg.errors = []
    context.on("request", lambda r: pg.requests.append(r.url))
    pg.on("pageerror", lambda e: pg.errors.append(str(e)))
    yield pg
    context.close()
    browser.close()
    pw.stop()


def canvas_pixels(page) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(page.locator("#canvas").screenshot())).convert("RGB"), dtype=int)


def drawn(pixels: np.ndarray) -> float:
    """The share of the canvas that is not background."""
    return float((np.abs(pixels - BACKGROUND).sum(axis=2) > 24).mean())


def frames(page) -> int:
    return int(page.locator("#canvas").get_attribute("data-frames") or 0)


def after_render(page, before: int) -> None:
    deadline = time.time() + 20
    while frames(page) <= before:
        assert time.time() < deadline, "the canvas was not drawn again"
        page.wait_for_timeout(50)


def ready(page) -> None:
    page.wait_for_selector("body[data-state=ready], body[data-state=error]", timeout=120_000)
    assert page.locator("body").get_attribute("data-state") == "ready", page.text_content("#message")


def only_this_host(page, server) -> None:
    others = [u for u in page.requests if not u.startswith((server.base + "/", "blob:", "data:"))]
    assert not others, others
    assert not [u for u in page.requests if KEY in u], "the API key went into a URL"
    assert not page.errors, page.errors


def test_the_viewer_draws_the_correction_with_ghosts_statuses_and_picked_confidence(page, server, cranfield):
    first, second = cranfield["corrections"]
    page.goto(f"{server.base}/viewer?assembly={cranfield['id']}&correction={first['id']}")
    # the service wants a key: asked once, kept for the tab's session, sent as a header
    page.wait_for_selector("body[data-state=key]", timeout=60_000)
    page.fill("#key", KEY)
    page.click("#key-form button")
    ready(page)

    rows = page.locator("#parts tbody tr")
    got = {rows.nth(i).get_attribute("data-instance"): rows.nth(i).get_attribute("data-status") for i in range(10)}
    assert rows.count() == 10
    assert got == {n: p["status"] for n, p in first["result"]["parts"].items()}
    for name, p in first["result"]["parts"].items():
        shown = page.locator(f'#parts tr[data-instance="{name}"] [data-field=confidence]').text_content()
        assert shown == f"{p['confidence']:.3f}"

    with_ghosts = canvas_pixels(page)
    assert drawn(with_ghosts) > 0.05, drawn(with_ghosts)
    n = frames(page)
    page.uncheck("#toggle-ghosts")
    after_render(page, n)
    without = canvas_pixels(page)
    changed = float((np.abs(with_ghosts - without).sum(axis=2) > 24).mean())
    assert changed > 0.01 and drawn(without) > 0.03, (changed, drawn(without))
    print(f"canvas drawn: {drawn(with_ghosts):.1%} with ghosts, {drawn(without):.1%} without; {changed:.1%} changed")

    # click a part in the 3-D view: the one drawn where plate_top's box centre falls
    point = page.evaluate("(name) => window.cadlocViewer.screenPoint(name)", "plate_top")
    n = frames(page)
    page.mouse.click(point["x"], point["y"])
    page.wait_for_selector("#details:not([hidden])", timeout=10_000)
    picked = page.locator("#details").get_attribute("data-instance")
    part = first["result"]["parts"][picked]
    assert page.locator("#details [data-field=confidence]").text_content() == f"{part['confidence']:.3f}"
    assert page.locator(f'#parts tr.selected[data-instance="{picked}"]').count() == 1
    mates = page.locator("#constraints tbody tr")
    assert mates.count() == max(1, len(part["constraints"]))
    if part["constraints"]:
        assert mates.first.locator("td").first.text_content() == part["constraints"][0]["kind"]
    after_render(page, n)  # the pick is highlighted in the view
    print(f"clicked plate_top's box centre: picked {picked}, confidence {part['confidence']:.3f}")

    ARTEFACTS.mkdir(parents=True, exist_ok=True)
    page.check("#toggle-ghosts")
    page.screenshot(path=str(ARTEFACTS / "viewer-cranfield.png"))

    # the picker over the history: the other correction, by its id in the address
    assert page.locator("#history option").count() == 2
    page.select_option("#history", second["id"])
    page.wait_for_url(f"**correction={second['id']}", timeout=10_000)
    ready(page)
    rows = page.locator("#parts tbody tr")
    got = {rows.nth(i).get_attribute("data-instance"): rows.nth(i).get_attribute("data-status") for i in range(10)}
    assert got == {n: p["status"] for n, p in second["result"]["parts"].items()}
    only_this_host(page, server)


def test_the_part_page_shows_the_model_and_its_features_table(page, server, cranfield):
    pid = server.call("GET", f"/v1/assemblies/{cranfield['id']}")["parts"]["plate_bottom"]
    features = server.call("GET", f"/v1/parts/{pid}")["features"]
    page.goto(f"{server.base}/viewer?part={pid}")
    ready(page)  # the key is still there: no prompt
    kinds = ("planes", "holes", "polygonal_holes", "pegs", "axes")
    ids = [f["id"] for k in kinds for f in features[k]]
    rows = page.locator("#features tbody tr")
    assert [rows.nth(i).get_attribute("data-feature") for i in range(rows.count())] == ids
    with_features = canvas_pixels(page)
    assert drawn(with_features) > 0.05
    n = frames(page)
    page.uncheck("#toggle-features")
    after_render(page, n)
    assert float((np.abs(with_features - canvas_pixels(page)).sum(axis=2) > 24).mean()) > 0.005
    only_this_host(page, server)


def test_an_experiment_run_through_the_service_is_linked_from_the_viewer(page, server, cranfield):
    jid = cranfield["experiment"]
    deadline = time.time() + 240
    while (job := server.call("GET", f"/v1/experiments/{jid}"))["status"] not in ("done", "failed"):
        assert time.time() < deadline, job
        time.sleep(0.5)
    assert job["status"] == "done", job["detail"]
    page.goto(f"{server.base}/viewer?assembly={cranfield['id']}")
    ready(page)
    page.wait_for_selector(f'#experiments [data-experiment="{jid}"] [data-figure]', timeout=60_000)
    figures = page.locator(f'#experiments [data-experiment="{jid}"] a[data-figure]')
    assert figures.count() == len(job["figures"]) == 9
    sizes = page.evaluate("() => [...document.querySelectorAll('#experiments img')].map(i => i.naturalWidth)")
    assert all(w > 100 for w in sizes), sizes
    assert all(figures.nth(i).get_attribute("href").startswith("blob:") for i in range(figures.count()))
    only_this_host(page, server)


def test_scene_glb_read_back_with_trimesh_matches_the_correction(server, cranfield):
    c = cranfield["corrections"][0]
    data = server.call("GET", f"/v1/assemblies/{cranfield['id']}/corrections/{c['id']}/scene.glb", raw=True)
    parts = c["result"]["parts"]
    doc = glb_json(data)
    [root] = doc["scenes"][0]["nodes"]
    assert doc["nodes"][root]["name"] == "world"
    beside = {doc["nodes"][i]["name"] for i in doc["nodes"][root]["children"]}
    instances = {n for n in beside if "/" not in n}
    assert instances == set(parts) and len(instances) == 10
    assert {n for n in beside if n.endswith("/observed")} == {f"{n}/observed" for n in c["poses"]["poses"]}
    assert {n for n in beside if n.endswith("/alternative")} == {
        f"{n}/alternative" for n, p in parts.items() if p["alternative"]
    }
    assert {n for n in beside if n.endswith("/spin")} == {f"{n}/spin" for n, p in parts.items() if p.get("spin_axis")}
    scene = load(data)
    for name, p in parts.items():
        assert np.allclose(local(scene, name), Pose.from_dict(p["pose"]).matrix(), atol=1e-9, rtol=0), name
        obs = c["poses"]["poses"][name]
        assert np.allclose(local(scene, f"{name}/observed"), Pose.from_dict(obs).matrix(), atol=1e-9, rtol=0)
        if p["alternative"]:
            alt = Pose.from_dict(p["alternative"]["pose"]).matrix()
            assert np.allclose(local(scene, f"{name}/alternative"), alt, atol=1e-9, rtol=0)
