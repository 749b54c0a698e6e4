"""docs/architecture.md names every module of the four packages (a new module needs its line there)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / "docs" / "architecture.md"


def _section(package: str) -> str:
    text = DOC.read_text()
    m = re.search(rf"^### `{package}/`\n(.*?)(?=^### |^## |\Z)", text, flags=re.S | re.M)
    assert m, f"no section for {package}/"
    return m.group(1)


@pytest.mark.parametrize("package", ["cad", "alignment", "robot", "service"])
def test_every_module_is_in_its_table(package):
    named = set(re.findall(r"`([a-z_0-9]+)/?`", _section(package)))
    modules = {p.stem for p in (ROOT / package).glob("*.py") if p.stem != "__init__"}
    modules |= {p.name for p in (ROOT / package).iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    assert modules - named == set()
