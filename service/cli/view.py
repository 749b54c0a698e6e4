"""`cadloc view`: the service's glTF scenes written offline (binary glTF, opens in any glTF viewer).

    cadloc view PART.step --out scene.glb
    cadloc view --correction C.json --poses P.json --assembly A.json [--parts DIR] --out scene.glb

A Correction holds no observed poses, hence `--poses` (the Poses document the correction was made from).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from .common import UsageError, read_json


def _pick(doc: Any, index: int | None, what: str, path: str) -> Any:
    """One document of a file that may hold a list of them (as `cadloc correct` writes for many)."""
    if not isinstance(doc, list):
        if index not in (None, 0):
            raise UsageError(f"{path}: holds one {what}, so --index must be 0")
        return doc
    if index is None:
        if len(doc) != 1:
            raise UsageError(f"{path}: holds {len(doc)} {what}s; pick one with --index")
        index = 0
    if not 0 <= index < len(doc):
        raise UsageError(f"{path}: holds {len(doc)} {what}s; --index {index} is out of range")
    return doc[index]


def _view(args: argparse.Namespace) -> int:
    from cadloc.service import scenes

    if args.file and args.correction:
        raise UsageError("give either a STEP file or --correction, not both")
    try:
        scene = _scene(args)
    except scenes.SceneError as exc:
        raise UsageError(exc.detail) from None
    out = Path(args.out)
    if not out.parent.is_dir():
        raise UsageError(f"{args.out}: the folder {out.parent} does not exist")
    data = scenes.to_glb(scene)
    out.write_bytes(data)
    print(f"cadloc: wrote {out} ({len(data)} bytes, {len(scene.graph.nodes) - 1} nodes)", file=sys.stderr)
    return 0


def _scene(args: argparse.Namespace) -> Any:
    from cadloc.service import scenes

    if args.file:
        from cadloc.cad.features import ExtractOptions
        from cadloc.cad.sandbox import extract_file

        if not Path(args.file).is_file():
            raise UsageError(f"{args.file}: no such STEP file")
        parts = extract_file(args.file, ExtractOptions(mesh=True))
        return scenes.part_scene(parts[0] if len(parts) == 1 else parts)
    else:
        if not (args.correction and args.poses and args.assembly):
            raise UsageError("a correction scene needs --correction, --poses and --assembly (and --parts DIR)")
        from cadloc.alignment.loading import load_assembly_parts
        from cadloc.alignment.model import Assembly, parse_poses

        assembly = Assembly.from_dict(read_json(args.assembly, "assembly"))
        correction = _pick(read_json(args.correction, "correction"), args.index, "correction", args.correction)
        poses = _pick(read_json(args.poses, "poses"), args.index, "poses", args.poses)
        observed = {k: o.pose for k, o in parse_poses(poses, assembly).items()}
        placed = scenes.placements(correction)
        unknown = sorted(set(placed) - set(assembly.parts))
        if unknown:
            raise UsageError(f"{args.correction}: instance(s) {', '.join(unknown)} are not in the assembly")
        features = load_assembly_parts(assembly, args.parts)
        by_instance = {inst: features[ref] for inst, ref in assembly.parts.items()}
    return scenes.correction_scene(correction, by_instance, observed)


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    v = sub.add_parser(
        "view",
        help="write a glTF scene (GLB): a part with its features, or a correction",
        description="Write the viewer's glTF scene offline: a STEP file's part(s) with their features, or a "
        "correction (corrected poses by status, observed ghosts, alternatives, free spins). Z-up world "
        "under a root node 'world' (glTF is Y-up), metres.",
    )
    v.add_argument("file", nargs="?", metavar="PART.step", help="a STEP file: its part(s) with their features")
    v.add_argument("--correction", metavar="C.json", help="a Correction document (as `cadloc correct --json`)")
    v.add_argument("--poses", metavar="P.json", help="the Poses the correction was made from (the ghosts)")
    v.add_argument("--assembly", metavar="A.json", help="the Assembly document")
    v.add_argument("--parts", metavar="DIR", help="directory of the parts' STEP files")
    v.add_argument("--index", type=int, help="which correction (and poses) of files holding a list")
    v.add_argument("--out", required=True, metavar="scene.glb", help="the file to write")
    v.set_defaults(func=_view)
