"""schemathesis against /openapi.json over every operation: no 5xx, and responses match the schema."""

from __future__ import annotations

import tempfile
from pathlib import Path

import pytest

schemathesis = pytest.importorskip("schemathesis")
from hypothesis import HealthCheck, settings  # noqa: E402

from cadloc.service.app import create_app  # noqa: E402
from cadloc.service.settings import Settings  # noqa: E402

APP = create_app(Settings(data_dir=Path(tempfile.mkdtemp(prefix="cadloc-schema-")), preload_cranfield=False))
schema = schemathesis.openapi.from_asgi("/openapi.json", APP)


@schema.parametrize()
@settings(max_examples=25, deadline=None, suppress_health_check=list(HealthCheck))
def test_no_server_errors_and_conforming_responses(case):
    response = case.call()
    assert response.status_code < 500, (case.method, case.path, response.status_code, response.text[:300])
    if response.status_code < 400:
        case.validate_response(response)
    else:
        body = response.json()
        assert isinstance(body.get("detail"), str) and body["detail"], body
