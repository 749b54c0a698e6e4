"""/docs and /redoc render with no network: loaded in Debian's chromium (playwright, headless), every
operation's summary is found in the page, and no request left the service's own address."""

from __future__ import annotations

import os
import shutil

import httpx
import pytest

from .servers import Server

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
pytestmark = pytest.mark.skipif(not os.path.exists(CHROMIUM), reason="Debian's chromium is not installed")
ARGS = [
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--disable-quic",
    "--disable-gpu",
    *(["--no-sandbox"] if os.geteuid() == 0 else []),
]


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    with Server(tmp_path_factory.mktemp("docs"), keys=False) as s:
        yield s


def test_docs_and_redoc_render_offline_with_every_operation(server):
    sync_api = pytest.importorskip("playwright.sync_api")
    spec = httpx.get(f"{server.url}/openapi.json").json()
    summaries = {op["summary"] for path in spec["paths"].values() for op in path.values()}
    assert len(summaries) >= 20
    requested: list[str] = []
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
        try:
            page = browser.new_page()
            page.on("request", lambda r: requested.append(r.url))
            page.goto(f"{server.url}/docs", wait_until="networkidle")
            page.wait_for_selector(".opblock-summary-description", timeout=30_000)
            shown = set(page.locator(".opblock-summary-description").all_inner_texts())
            assert summaries <= shown, summaries - shown
            page.goto(f"{server.url}/redoc", wait_until="networkidle")
            page.wait_for_selector("h2", timeout=30_000)
            text = page.inner_text("body")
            missing = [s for s in summaries if s not in text]
            assert not missing, missing
        finally:
            browser.close()
    own = f"http://127.0.0.1:{server.port}/"
    assert requested and all(u.startswith(own) or u.startswith(("data:", "blob:")) for u in requested), [
        u for u in requested if not u.startswith(own)
    ]
