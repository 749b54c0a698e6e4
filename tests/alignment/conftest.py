"""Fixtures of the alignment tests: features from the JSON fixtures (`fixtures.py`), no kernel needed."""

from __future__ import annotations

import pytest

from cadloc.cad.model import PartFeatures

from .fixtures import load


@pytest.fixture(scope="session")
def parts() -> dict[str, PartFeatures]:
    """The constructed test parts (with meshes), by name."""
    return load("parts")


@pytest.fixture(scope="session")
def cranfield_features() -> dict[str, PartFeatures]:
    """The seven Cranfield products (with meshes), by product name: the JSON fixture, in place of the
    kernel-built features of the top-level conftest."""
    return load("cranfield")
