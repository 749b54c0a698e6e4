"""The `cadloc` command line: a thin face over the same functions the service calls, one module per
domain (`cad`, `alignment`, `robot`, `serve`), the human-readable tables in `tables`.

Exit codes: 0 success, 2 bad input (one line on stderr naming the file and the reason), 1 internal error.
"""

from __future__ import annotations

import argparse
import sys

from cadloc.alignment.errors import AlignmentError
from cadloc.cad.errors import CadError
from cadloc.robot.errors import RobotError

from . import alignment, cad, robot, serve, view
from .common import UsageError

__all__ = ["UsageError", "build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="cadloc", description="CAD-driven assembly localization.")
    sub = parser.add_subparsers(dest="command", required=True)
    cad.register(sub)
    serve.register(sub)
    view.register(sub)
    exp = sub.add_parser("experiment", help="run an experiment of the seed paper")
    experiments = exp.add_subparsers(dest="experiment", required=True)
    alignment.register(sub, experiments)
    robot.register(sub, experiments)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except (CadError, UsageError) as exc:
        print(f"cadloc: {exc}", file=sys.stderr)
        return 2
    except (AlignmentError, RobotError) as exc:
        print(f"cadloc: {exc.detail}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        return 0
    except Exception as exc:  # a bug: say so in one line, keep the traceback for -X dev users
        print(f"cadloc: internal error: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
