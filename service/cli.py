"""The `cadloc` command line: a thin face over the same functions the service calls.

Exit codes: 0 success, 2 bad input (one line on stderr naming the file and the reason), 1 internal error.
"""

from __future__ import annotations

import argparse
import json
import sys

from cadloc.cad.errors import CadError


class UsageError(Exception):
    """Bad input that is not a CAD file's fault (a missing directory, bad option values)."""


def _features(args: argparse.Namespace) -> int:
    from cadloc.cad.features import ExtractOptions
    from cadloc.cad.sandbox import extract_file

    options = ExtractOptions(mesh=args.mesh)
    parts = []
    for f in args.files:
        parts.extend(extract_file(f, options, timeout=args.timeout))
    if args.json:
        json.dump({"parts": [p.to_dict(mesh=args.mesh) for p in parts]}, sys.stdout)
        sys.stdout.write("\n")
    else:
        sys.stdout.write(format_table(parts))
    return 0


def format_table(parts) -> str:
    """A human-readable summary of PartFeatures (millimetres and degrees, labelled)."""
    lines = []
    for p in parts:
        lines.append(f"{p.name}  (product {p.product}, id {p.id}, source units {p.source_units})")
        com = ", ".join(f"{c * 1e3:.2f}" for c in p.mass.center_of_mass)
        sym = "continuous" if p.symmetry.continuous is not None else f"order {p.symmetry.order}"
        lines.append(f"  volume {p.mass.volume * 1e9:.1f} mm^3   centre of mass ({com}) mm   symmetry {sym}")
        lines.append(f"  planes {len(p.planes)}  resting {len(p.resting_planes)}  holes {len(p.holes)}  "
                     f"polygonal holes {len(p.polygonal_holes)}  pegs {len(p.pegs)}  axes {len(p.axes)}")
        if p.holes:
            lines.append("  hole        dia mm   depth mm  through  openings (countersink / counterbore dia mm)")
        for h in p.holes:
            mouths = []
            for o in h.openings:
                bits = []
                if o.countersink:
                    bits.append(f"csk {2e3 * o.countersink.radius:.2f}")
                if o.counterbore:
                    bits.append(f"cbore {2e3 * o.counterbore.radius:.2f}")
                mouths.append("+".join(bits) or "plain")
            lines.append(f"  {h.id:<10} {2e3 * h.radius:8.3f} {1e3 * h.depth:9.3f}  {'yes' if h.through else 'no':<7}  "
                         + ", ".join(mouths))
        for h in p.polygonal_holes:
            lines.append(f"  {h.id:<10} {h.sides}-sided {1e3 * h.width:.2f} x {1e3 * h.height:.2f} mm, "
                         f"corner R{1e3 * h.corner_radius:.2f}, depth {1e3 * h.depth:.2f} mm, "
                         f"{'through' if h.through else 'blind'}")
        for g in p.pegs:
            size = (f"dia {2e3 * g.radius:.2f}" if g.shape == "round"
                    else f"{1e3 * g.width:.2f} x {1e3 * g.height:.2f}")
            lines.append(f"  {g.id:<10} {g.shape} peg {size} mm, length {1e3 * g.length:.2f} mm")
        lines.append("")
    return "\n".join(lines)


def _cranfield(args: argparse.Namespace) -> int:
    from cadloc.cad.cranfield import write_cranfield

    paths = write_cranfield(args.out)
    for name, path in paths.items():
        print(f"{name}\t{path}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="cadloc", description="CAD-driven assembly localization.")
    sub = parser.add_subparsers(dest="command", required=True)

    feat = sub.add_parser("features", help="extract assembly features from STEP files")
    feat.add_argument("files", nargs="+", metavar="FILE")
    feat.add_argument("--json", action="store_true", help="print the contract's JSON document")
    feat.add_argument("--mesh", action="store_true", help="include each part's mesh (with --json)")
    feat.add_argument("--timeout", type=float, default=120.0, help="seconds allowed per file (default 120)")
    feat.set_defaults(func=_features)

    cran = sub.add_parser("cranfield", help="write the Cranfield benchmark's STEP files")
    cran.add_argument("--out", default="out/cranfield", help="directory for the STEP files")
    cran.set_defaults(func=_cranfield)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (CadError, UsageError) as exc:
        print(f"cadloc: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        return 0
    except Exception as exc:  # a bug: say so in one line, keep the traceback for -X dev users
        print(f"cadloc: internal error: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
