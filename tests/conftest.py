"""Fixtures shared across the test packages."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def cranfield_features():
    """Features (with meshes) of the seven Cranfield products, read back from their STEP files."""
    from cadloc.cad.cranfield import cranfield_features as build

    return build()


@pytest.fixture(scope="session")
def cranfield_step(tmp_path_factory):
    """The Cranfield assembly's STEP files (assembly and one per product), written once."""
    from cadloc.cad.cranfield import write_cranfield

    return write_cranfield(tmp_path_factory.mktemp("cranfield"))
