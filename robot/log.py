"""Measurement logs (JSONL, one measurement a line, the first line optionally the config; or a ROS bag)
and their replay."""

from __future__ import annotations

import json
from pathlib import Path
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
    except IsADirectoryError:
        raise LogNotFound(
            f"{path}: a folder, not a JSONL log (a rosbag2 folder needs --config with a 'ros' map)"
        ) from None
    out = []
    with fh:
        for i, line in enumerate(fh, 1):
            if not line.strip():
                continue
            try:
                out.append((i, json.loads(line)))
            except json.JSONDecodeError as exc:
                raise InvalidMeasurement(f"{path}: line {i}: not valid JSON ({exc.msg})") from None
            except UnicodeDecodeError:
                raise InvalidMeasurement(f"{path}: line {i}: not UTF-8 text") from None
    return out


def replay(lines: list[tuple[int, Any]], config_doc: Any = None, **kw: Any) -> Localizer:
    """Run the localizer over a parsed log (its first line may be the config, which `config_doc`
    overrides); returns the localizer with its trajectory."""
    if lines and isinstance(lines[0][1], dict) and lines[0][1].get("type") == "config":
        config_doc = config_doc or lines[0][1]
        lines = lines[1:]
    if config_doc is None:
        raise InvalidConfig("The log has no config line and no --config was given.")
    loc = Localizer(parse_config(config_doc, default_id="robot"), **kw)
    for n, m in lines:
        loc.push(m, line=n)
    loc.flush()
    return loc


def replay_bag(path: str | Path, config_doc: Any, **kw: Any) -> Localizer:
    """Run the localizer over a ROS 1 or ROS 2 bag, topics as the config's "ros" map names them;
    mounts found in the bag's /tf_static fill the config's missing "imu" and "lidar" sensors."""
    from .bags import read_bag

    if config_doc is None:
        raise InvalidConfig("A bag needs --config: a RobotConfig with a 'ros' map of its topics.")
    cfg = parse_config(config_doc, default_id="robot")
    docs, mounts = read_bag(path, cfg.ros)
    if mounts and isinstance(config_doc, dict):
        sensors = dict(config_doc.get("sensors") or {})
        for name, mount in mounts.items():
            sensors.setdefault(name, mount.to_dict())
        config_doc = {**config_doc, "sensors": sensors}
    loc = Localizer(parse_config(config_doc, default_id="robot"), **kw)
    for n, m in docs:
        loc.push(m, line=n)
    loc.flush()
    return loc
