"""`cadloc features` and `cadloc cranfield`: STEP files in, features (or the benchmark's STEP files) out."""

from __future__ import annotations

import argparse
import json
import sys

from .tables import features_table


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
        sys.stdout.write(features_table(parts))
    return 0


def _cranfield(args: argparse.Namespace) -> int:
    from cadloc.cad.cranfield import write_cranfield

    paths = write_cranfield(args.out)
    for name, path in paths.items():
        print(f"{name}\t{path}")
    return 0


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    feat = sub.add_parser("features", help="extract assembly features from STEP files")
    feat.add_argument("files", nargs="+", metavar="FILE")
    feat.add_argument("--json", action="store_true", help="print the contract's JSON document")
    feat.add_argument("--mesh", action="store_true", help="include each part's mesh (with --json)")
    feat.add_argument("--timeout", type=float, default=120.0, help="seconds allowed per file (default 120)")
    feat.set_defaults(func=_features)

    cran = sub.add_parser("cranfield", help="write the Cranfield benchmark's STEP files")
    cran.add_argument("--out", default="out/cranfield", help="directory for the STEP files")
    cran.set_defaults(func=_cranfield)
