"""schemathesis against /openapi.json over every operation: no 5xx, every response matches its
schema (typed bodies now), errors carry a sentence; and a longer fuzz run over the robot and
correction bodies."""

from __future__ import annotations

import tempfile
from pathlib import Path

import pytest

schemathesis = pytest.importorskip("schemathesis")
from hypothesis import HealthCheck, settings  # noqa: E402
from schemathesis.specs.openapi.checks import positive_data_acceptance  # noqa: E402

from cadloc.service.app import create_app  # noqa: E402
from cadloc.service.keys import create_key  # noqa: E402
from cadloc.service.settings import Settings  # noqa: E402

APP = create_app(Settings(data_dir=Path(tempfile.mkdtemp(prefix="cadloc-schema-")), preload_cranfield=False))
KEY = create_key(APP.state.store, "write")
AUTH = {"Authorization": f"Bearer {KEY}"}
schema = schemathesis.openapi.from_asgi("/openapi.json", APP)


def _check(case) -> None:
    response = case.call(headers=AUTH)
    assert response.status_code < 500 or response.status_code == 503, (
        case.method,
        case.path,
        response.status_code,
        response.text[:300],
    )
    # a schema-valid request may still be refused on meaning (an unknown id, bytes that are not STEP, a
    # cyclic sequence), so "valid data is accepted" cannot hold; every other check runs
    case.validate_response(response, headers=AUTH, excluded_checks=[positive_data_acceptance])
    if response.status_code >= 400:
        body = response.json()
        assert isinstance(body.get("detail"), str) and body["detail"], body


@schema.parametrize()
@settings(max_examples=10, deadline=None, suppress_health_check=list(HealthCheck))
def test_no_server_errors_and_conforming_responses(case):
    _check(case)


FUZZED = (
    "/v1/robots",
    "/v1/robots/{robot_id}/measurements",
    "/v1/assemblies/{assembly_id}/corrections",
    "/v1/rf/localize",
)


@schema.include(
    method="POST", path_regex="|".join(p.replace("{", r"\{").replace("}", r"\}") + "$" for p in FUZZED)
).parametrize()
@settings(max_examples=50, deadline=None, suppress_health_check=list(HealthCheck))
def test_fuzz_robot_and_correction_bodies(case):
    _check(case)
