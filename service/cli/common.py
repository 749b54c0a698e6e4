"""What every command of the CLI shares: the bad-input error and reading JSON files."""

from __future__ import annotations

import json
from typing import Any


class UsageError(Exception):
    """Bad input that is not a CAD file's fault (a missing directory, bad option values)."""


def read_json(path: str, what: str) -> Any:
    """The JSON document in `path`; a missing file or bad JSON is a UsageError naming it."""
    try:
        with open(path, encoding="utf-8") as fh:
            return json.load(fh)
    except FileNotFoundError:
        raise UsageError(f"{path}: no such {what} file") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise UsageError(f"{path}: not valid JSON ({exc})") from None
