"""The viewer's static files: three.js vendored at its pinned version with its licence and checksums,
every import the page makes resolvable from the package (no CDN), the files in the package data, and
the page served with a policy that keeps it on this origin."""

from __future__ import annotations

import fnmatch
import hashlib
import json
import posixpath
import re
import tomllib
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from cadloc.service.app import create_app
from cadloc.service.routers.viewer import STATIC, THREE_VERSION
from cadloc.service.settings import Settings

ROOT = Path(__file__).resolve().parents[2]
THREE = STATIC / "three"


def importmap() -> dict[str, str]:
    html = (STATIC / "viewer.html").read_text()
    m = re.search(r'<script type="importmap">(.*?)</script>', html, re.S)
    assert m, "viewer.html has no importmap"
    return json.loads(m.group(1))["imports"]


def resolve(spec: str, importer: str) -> str:
    """A module specifier as the browser resolves it: through the importmap, or relative to its importer."""
    if spec.startswith(("./", "../")):
        return posixpath.normpath(posixpath.join(posixpath.dirname(importer), spec))
    imports = importmap()
    if spec in imports:
        return imports[spec]
    for prefix, target in imports.items():
        if prefix.endswith("/") and spec.startswith(prefix):
            return target + spec[len(prefix) :]
    raise AssertionError(f"{importer}: '{spec}' resolves to nothing (a bare specifier outside the importmap)")


def local(url: str) -> Path:
    assert url.startswith("/viewer/static/"), url
    return STATIC / url.removeprefix("/viewer/static/")


def test_three_is_pinned_with_its_licence_and_checksums():
    sums = {}
    for line in (THREE / "SHA256SUMS").read_text().splitlines():
        digest, name = line.split(maxsplit=1)
        sums[name] = digest
    files = {p.relative_to(THREE).as_posix() for p in THREE.rglob("*") if p.is_file()} - {"SHA256SUMS", "README.md"}
    assert set(sums) == files
    for name, digest in sums.items():
        assert hashlib.sha256((THREE / name).read_bytes()).hexdigest() == digest, name
    assert "MIT License" in (THREE / "LICENSE").read_text()
    revision = re.search(r"const REVISION = '(\d+)'", (THREE / "three.core.js").read_text()).group(1)
    assert THREE_VERSION == f"0.{revision}.0"
    assert f"**{THREE_VERSION}**" in (THREE / "README.md").read_text()


def test_every_module_the_page_loads_is_in_the_package_and_nothing_comes_from_another_host():
    html = (STATIC / "viewer.html").read_text()
    [entry] = re.findall(r'<script type="module" src="([^"]+)"', html)
    seen, todo = set(), [entry]
    while todo:
        url = todo.pop()
        if url in seen:
            continue
        seen.add(url)
        path = local(url)
        assert path.is_file(), url
        text = path.read_text()
        for spec in re.findall(r"""^\s*(?:import|export)\b[^'"]*?\bfrom\s*['"]([^'"]+)['"]""", text, re.M):
            todo.append(resolve(spec, url))
    assert {"/viewer/static/three/three.module.js", "/viewer/static/three/three.core.js"} <= seen
    assert "/viewer/static/three/addons/loaders/GLTFLoader.js" in seen
    assert "/viewer/static/three/addons/utils/BufferGeometryUtils.js" in seen
    for name in ("viewer.html", "viewer.js"):
        assert not re.search(r"https?://", (STATIC / name).read_text()), f"{name} names another host"


def test_the_static_files_are_package_data():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    patterns = config["package-data"]["cadloc.service"]
    files = [p.relative_to(ROOT / "service").as_posix() for p in STATIC.rglob("*") if p.is_file()]
    missing = [f for f in files if not any(fnmatch.fnmatchcase(f, pat) for pat in patterns)]
    assert not missing, missing


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    app = create_app(Settings(data_dir=tmp_path_factory.mktemp("data"), preload_cranfield=False))
    with TestClient(app) as c:
        yield c


def test_the_page_and_its_files_are_served_with_a_same_origin_policy(client):
    r = client.get("/viewer")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    csp = r.headers["content-security-policy"]
    assert "default-src 'none'" in csp and "connect-src 'self'" in csp and "script-src 'self' 'sha256-" in csp
    body = r.text
    m = re.search(r'<script type="importmap">(.*?)</script>', body, re.S)
    import base64

    digest = base64.b64encode(hashlib.sha256(m.group(1).encode()).digest()).decode()
    assert f"'sha256-{digest}'" in csp  # the importmap is the one inline script allowed
    js = client.get("/viewer/static/three/three.module.js")
    assert js.status_code == 200 and js.headers["content-type"].startswith("text/javascript")
    assert js.content == (THREE / "three.module.js").read_bytes()
    for bad in ("/viewer/static/../routers/viewer.py", "/viewer/static/viewer.html", "/viewer/static/nope.js"):
        r = client.get(bad)
        assert r.status_code == 404 and r.json()["detail"], bad
    assert "/viewer" not in client.get("/openapi.json").json()["paths"]
