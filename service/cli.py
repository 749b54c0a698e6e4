"""The `cadloc` command line: a thin face over the same functions the service calls.

Exit codes: 0 success, 2 bad input (one line on stderr naming the file and the reason), 1 internal error.
"""

from __future__ import annotations

import argparse
import json
import sys

from cadloc.alignment.errors import AlignmentError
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


def _read_json(path: str, what: str):
    try:
        with open(path, encoding="utf-8") as fh:
            return json.load(fh)
    except FileNotFoundError:
        raise UsageError(f"{path}: no such {what} file") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise UsageError(f"{path}: not valid JSON ({exc})") from None


def _experiment(args: argparse.Namespace) -> int:
    from cadloc.alignment.experiment import ExperimentConfig, default_workers, run_experiment
    from cadloc.alignment.noise import noise_model
    from cadloc.cad.cranfield import cranfield_features, cranfield_layout

    if args.runs < 1:
        raise UsageError("--runs must be at least 1")
    noise_model(args.noise)  # reject an unknown level before the slow part
    features = cranfield_features()
    instances, sequence = cranfield_layout()
    config = ExperimentConfig(runs=args.runs, seed=args.seed, noise=args.noise, told=args.told,
                              method=args.method, workers=args.workers or default_workers())
    bar = None
    if sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=args.runs, unit="run", desc=f"{args.method} {args.noise}", file=sys.stderr)
    res = run_experiment(features, instances, sequence, config, progress=bar.update if bar else None)
    if bar:
        bar.close()
    if args.plots:
        from cadloc.alignment.plots import write_plots

        write_plots(res, args.plots)
    if not args.runs_data:
        res.pop("runs_data")
    if args.json:
        json.dump(res, sys.stdout)
        sys.stdout.write("\n")
    else:
        from cadloc.service.reports import experiment_table

        sys.stdout.write(experiment_table(res))
    return 0


def load_assembly_parts(assembly, parts_dir: str | None) -> dict:
    """Features for every part reference of the assembly: a STEP file name in `parts_dir`, or a part
    id, product or instance name found in one of its STEP files."""
    from pathlib import Path

    from cadloc.alignment.errors import UnknownPart
    from cadloc.cad.features import ExtractOptions
    from cadloc.cad.sandbox import extract_file

    folder = Path(parts_dir) if parts_dir else Path(".")
    if parts_dir and not folder.is_dir():
        raise UsageError(f"{parts_dir}: no such directory")
    options = ExtractOptions(mesh=True)
    found: dict = {}
    index = None
    for ref in sorted(set(assembly.parts.values())):
        path = folder / ref
        if path.is_file():
            parts = extract_file(path, options)
            if len(parts) != 1:
                raise UsageError(f"{path}: holds {len(parts)} parts; name one single-part STEP file per "
                                 "instance, or refer to the parts by id")
            found[ref] = parts[0]
            continue
        if index is None:
            index = {}
            for f in sorted(folder.glob("*.st*p")):
                for p in extract_file(f, options):
                    for key in (p.id, p.product, p.name):
                        index.setdefault(key, p)
        if ref not in index:
            raise UnknownPart(f"Part '{ref}' is neither a STEP file in {folder} nor a part in one.")
        found[ref] = index[ref]
    return found


def _correct(args: argparse.Namespace) -> int:
    from cadloc.alignment.correction import correct
    from cadloc.alignment.model import Assembly, parse_poses

    if args.assembly.lower().endswith((".step", ".stp")):
        from cadloc.alignment.seed import assembly_from_parts
        from cadloc.cad.features import ExtractOptions
        from cadloc.cad.sandbox import extract_file

        parts_list = extract_file(args.assembly, ExtractOptions(mesh=True))
        assembly = assembly_from_parts(parts_list)
        parts = {p.id: p for p in parts_list}
    else:
        assembly = Assembly.from_dict(_read_json(args.assembly, "assembly"))
        parts = load_assembly_parts(assembly, args.parts)
    doc = _read_json(args.poses, "poses")
    many = isinstance(doc, list)
    observations = [parse_poses(d, assembly) for d in (doc if many else [doc])]
    results = [correct(assembly, parts, obs).to_dict() for obs in observations]
    if args.json:
        json.dump(results if many else results[0], sys.stdout)
        sys.stdout.write("\n")
    else:
        from cadloc.service.reports import correction_table

        sys.stdout.write("\n".join(correction_table(r) for r in results))
    return 0


def _assembly(args: argparse.Namespace) -> int:
    from cadloc.alignment.seed import assembly_from_parts
    from cadloc.cad.features import ExtractOptions
    from cadloc.cad.sandbox import extract_file

    parts = extract_file(args.file, ExtractOptions(mesh=True))
    asm = assembly_from_parts(parts, base=args.base)
    json.dump(asm.to_dict(), sys.stdout, indent=1 if not args.json else None)
    sys.stdout.write("\n")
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

    exp = sub.add_parser("experiment", help="run an experiment of the seed paper")
    exp_sub = exp.add_subparsers(dest="experiment", required=True)
    ec = exp_sub.add_parser("cranfield", help="pose correction on the Cranfield assembly under vision noise")
    ec.add_argument("--runs", type=int, default=100, help="observations of the whole assembly (default 100)")
    ec.add_argument("--seed", type=int, default=0)
    ec.add_argument("--noise", default="table1", help="table1 (default), stress, mild; -zero-mean suffix too")
    ec.add_argument("--told", choices=["matched", "zero-mean"], default="matched",
                    help="the noise model the solver is told: the simulated one, or zero-mean of its spread")
    ec.add_argument("--method", choices=["ours", "nearest"], default="ours")
    ec.add_argument("--json", action="store_true")
    ec.add_argument("--plots", metavar="DIR", help="write the paper's figures (PNG) here")
    ec.add_argument("--workers", type=int, default=0, help="processes (default: up to 4, one per core)")
    ec.add_argument("--runs-data", action="store_true", help="with --json: include every run's errors")
    ec.set_defaults(func=_experiment)

    cor = sub.add_parser("correct", help="correct observed poses of an assembly's parts")
    cor.add_argument("--assembly", required=True, help="Assembly JSON, or an assembly STEP to seed it from")
    cor.add_argument("--poses", required=True, help="Poses JSON (one object, or a list of them)")
    cor.add_argument("--parts", metavar="DIR", help="directory of the parts' STEP files")
    cor.add_argument("--json", action="store_true")
    cor.set_defaults(func=_correct)

    asm = sub.add_parser("assembly", help="seed an Assembly document from an assembly STEP file")
    asm.add_argument("file", metavar="FILE")
    asm.add_argument("--base", help="the base instance (default: the largest part)")
    asm.add_argument("--json", action="store_true", help="compact JSON")
    asm.set_defaults(func=_assembly)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (CadError, UsageError) as exc:
        print(f"cadloc: {exc}", file=sys.stderr)
        return 2
    except AlignmentError as exc:
        print(f"cadloc: {exc.detail}", file=sys.stderr)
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
