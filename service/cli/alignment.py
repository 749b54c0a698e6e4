"""`cadloc correct`, `cadloc assembly` and `cadloc experiment cranfield`: pose correction from the shell."""

from __future__ import annotations

import argparse
import json
import sys

from .common import UsageError, read_json


def _experiment(args: argparse.Namespace) -> int:
    from cadloc.alignment.experiment import ExperimentConfig, default_workers, run_experiment
    from cadloc.alignment.noise import noise_model
    from cadloc.cad.cranfield import cranfield_features, cranfield_layout

    if args.runs < 1:
        raise UsageError("--runs must be at least 1")
    noise_model(args.noise)  # reject an unknown level before the slow part
    features = cranfield_features()
    instances, sequence = cranfield_layout()
    config = ExperimentConfig(
        runs=args.runs,
        seed=args.seed,
        noise=args.noise,
        told=args.told,
        method=args.method,
        workers=args.workers or default_workers(),
    )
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
        from .tables import experiment_table

        sys.stdout.write(experiment_table(res))
    return 0


def _correct(args: argparse.Namespace) -> int:
    from cadloc.alignment.correction import correct_many
    from cadloc.alignment.model import Assembly, parse_poses

    if args.assembly.lower().endswith((".step", ".stp")):
        from cadloc.alignment.loading import assembly_from_step

        assembly, parts = assembly_from_step(args.assembly)
    else:
        from cadloc.alignment.loading import load_assembly_parts

        assembly = Assembly.from_dict(read_json(args.assembly, "assembly"))
        parts = load_assembly_parts(assembly, args.parts)
    doc = read_json(args.poses, "poses")
    many = isinstance(doc, list)
    observations = [parse_poses(d, assembly) for d in (doc if many else [doc])]
    results = [c.to_dict() for c in correct_many(assembly, parts, observations)]  # one compiled plan for all
    if args.json:
        json.dump(results if many else results[0], sys.stdout)
        sys.stdout.write("\n")
    else:
        from .tables import correction_table

        sys.stdout.write("\n".join(correction_table(r) for r in results))
    return 0


def _assembly(args: argparse.Namespace) -> int:
    from cadloc.alignment.loading import assembly_from_step

    asm, _ = assembly_from_step(args.file, base=args.base)  # named for the file, as the service names it
    json.dump(asm.to_dict(), sys.stdout, indent=1 if not args.json else None)
    sys.stdout.write("\n")
    return 0


def register(
    sub: argparse._SubParsersAction[argparse.ArgumentParser],
    experiments: argparse._SubParsersAction[argparse.ArgumentParser],
) -> None:
    ec = experiments.add_parser("cranfield", help="pose correction on the Cranfield assembly under vision noise")
    ec.add_argument("--runs", type=int, default=100, help="observations of the whole assembly (default 100)")
    ec.add_argument("--seed", type=int, default=0)
    ec.add_argument("--noise", default="table1", help="table1 (default), stress, mild; -zero-mean suffix too")
    ec.add_argument(
        "--told",
        choices=["matched", "zero-mean"],
        default="matched",
        help="the noise model the solver is told: the simulated one, or zero-mean of its spread",
    )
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
