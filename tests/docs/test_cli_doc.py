"""docs/cli.md names every command and every option of the `cadloc` parser, and nothing it lacks."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

from cadloc.service.cli import build_parser

DOC = Path(__file__).resolve().parents[2] / "docs" / "cli.md"


def commands(parser: argparse.ArgumentParser, prefix: str = "") -> dict[str, set[str]]:
    """Every leaf command ('robot replay', ...) with its long options and positional names."""
    out: dict[str, set[str]] = {}
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        opts = set()
        for a in parser._actions:
            if isinstance(a, argparse._HelpAction):
                continue
            opts.update(s for s in a.option_strings if s.startswith("--"))
        out[prefix.strip()] = opts
        return out
    for name, child in subs[0].choices.items():
        out.update(commands(child, f"{prefix} {name}"))
    return out


def documented() -> dict[str, set[str]]:
    """The page's `## cadloc <command>` sections, with the `--options` each mentions."""
    text = DOC.read_text()
    sections = re.split(r"^## `cadloc ([a-z ]+)`\s*$", text, flags=re.M)
    return {
        sections[i].strip(): set(re.findall(r"(--[a-z][a-z-]*)", sections[i + 1])) for i in range(1, len(sections), 2)
    }


def test_every_command_has_a_section_and_no_section_is_stale():
    assert set(commands(build_parser())) == set(documented())


def test_every_option_is_documented_and_every_documented_option_exists():
    parsed, doc = commands(build_parser()), documented()
    for command, options in parsed.items():
        assert options == doc[command], (command, options ^ doc[command])
