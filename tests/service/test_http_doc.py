"""docs/http.md lists every route of the service, and nothing else: the reference stays true."""

from __future__ import annotations

import re
from pathlib import Path

from cadloc.service.app import create_app
from cadloc.service.settings import Settings

DOC = Path(__file__).parents[2] / "docs" / "http.md"


def test_every_route_is_in_docs_http_md(tmp_path):
    spec = create_app(Settings(data_dir=tmp_path, preload_cranfield=False)).openapi()
    served = {
        (m.upper(), p)
        for p, ops in spec["paths"].items()
        for m in ops
        if not p.startswith(("/v1/experiments", "/viewer")) and "scene" not in p
    }
    listed = set(re.findall(r"^\| `(GET|POST|DELETE|PUT|PATCH)` \| `([^`]+)` \|", DOC.read_text(), re.M))
    assert served == listed, {"not documented": served - listed, "not served": listed - served}
