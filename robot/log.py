"""Measurement logs (JSONL, one measurement a line, the first line optionally the config) and their replay."""

from __future__ import annotations

import json
from typing import Any

from .config import parse_config
from .errors import InvalidConfig, InvalidMeasurement, LogNotFound
from .localizer import Localizer


def read_log(path: str) -> list[tuple[int, Any]]:
    """(line number, parsed object) for every non-blank line of a JSONL log; a line that is not JSON is named."""
    try:
        fh = open(path, encoding="utf-8")
    except FileNotFoundError:
        raise LogNotFound(f"{path}: no such log file") from None
    out = []
    with fh:
        for i, line in enumerate(fh, 1):
            if not line.strip():
                continue
            try:
                out.append((i, json.loads(line)))
            except json.JSONDecodeError as exc:
                raise InvalidMeasurement(f"{path}: line {i}: not valid JSON ({exc.msg})") from None
    return out


def replay(lines: list[tuple[int, Any]], config_doc: Any = None) -> Localizer:
    """Run the localizer over a parsed log (its first line may be the config, which `config_doc`
    overrides); returns the localizer with its trajectory."""
    if lines and isinstance(lines[0][1], dict) and lines[0][1].get("type") == "config":
        config_doc = config_doc or lines[0][1]
        lines = lines[1:]
    if config_doc is None:
        raise InvalidConfig("The log has no config line and no --config was given.")
    loc = Localizer(parse_config(config_doc, default_id="robot"))
    for n, m in lines:
        loc.push(m, line=n)
    loc.flush()
    return loc
