"""The `cadloc` command line: a thin face over the same functions the service calls.

Exit codes: 0 success, 2 bad input (one line on stderr naming the file and the reason), 1 internal error.
"""

from __future__ import annotations

import argparse
import json
import sys

from cadloc.alignment.errors import AlignmentError
from cadloc.cad.errors import CadError
from cadloc.robot.errors import RobotError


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


def _read_log(path: str) -> list[tuple[int, object]]:
    """(line number, parsed object) of a JSONL log; a line that is not JSON is named."""
    try:
        fh = open(path, encoding="utf-8")
    except FileNotFoundError:
        raise UsageError(f"{path}: no such log file") from None
    out = []
    with fh:
        for i, line in enumerate(fh, 1):
            if not line.strip():
                continue
            try:
                out.append((i, json.loads(line)))
            except json.JSONDecodeError as exc:
                raise UsageError(f"{path}: line {i}: not valid JSON ({exc.msg})") from None
    return out


def replay_log(lines: list[tuple[int, object]], config_doc=None):
    """Run the localizer over a parsed log (its first line may be the config); returns the localizer."""
    from cadloc.robot.config import parse_config
    from cadloc.robot.errors import InvalidConfig
    from cadloc.robot.localizer import Localizer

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


def _robot_replay(args: argparse.Namespace) -> int:
    config = _read_json(args.config, "config") if args.config else None
    loc = replay_log(_read_log(args.log), config)
    if args.json:
        json.dump({"trajectory": loc.trajectory, "gates": {"accepted": loc.ekf.stats.accepted,
                                                           "rejected": loc.ekf.stats.rejected}}, sys.stdout)
        sys.stdout.write("\n")
    else:
        import math

        print(f"{'t s':>10} {'x m':>10} {'y m':>10} {'yaw deg':>9} {'sd x mm':>8} {'sd y mm':>8} {'sd yaw deg':>10}")
        step = max(1, len(loc.trajectory) // 40)
        for e in loc.trajectory[::step] + ([loc.trajectory[-1]] if loc.trajectory else []):
            c = e["covariance"]
            print(f"{e['t']:10.3f} {e['x']:10.4f} {e['y']:10.4f} {math.degrees(e['yaw']):9.2f} "
                  f"{1e3 * math.sqrt(c[0][0]):8.1f} {1e3 * math.sqrt(c[1][1]):8.1f} {math.degrees(math.sqrt(c[2][2])):10.3f}")
        print(f"fixes accepted {loc.ekf.stats.accepted}, rejected by the gates {loc.ekf.stats.rejected}")
    return 0


def _robot_evaluate(args: argparse.Namespace) -> int:
    from cadloc.robot.evaluate import evaluate

    loc = replay_log(_read_log(args.log), _read_json(args.config, "config") if args.config else None)
    truth = [m for _, m in _read_log(args.truth)]
    res = evaluate(loc.trajectory, truth, interval=args.interval)
    if args.json:
        json.dump(res, sys.stdout)
        sys.stdout.write("\n")
    else:
        n = res.get("nees", {})
        print(f"ATE {res['ate'] * 1e3:.1f} mm, RPE over {args.interval:g} s {res['rpe'] * 1e3:.1f} mm, "
              f"final error {res['final_error'] * 1e3:.1f} mm, {res['samples']} samples")
        if n:
            print(f"NEES mean {n['mean']:.2f} (3 dof; 95% band for the mean {n['bounds_95'][0]:.2f} .. "
                  f"{n['bounds_95'][1]:.2f}), {n['inside_95']:.1%} of samples under their 95% bound")
    return 0


def _robot_simulate(args: argparse.Namespace) -> int:
    from pathlib import Path

    from cadloc.robot.simulate import SimConfig, simulate

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    config, log, truth = simulate(args.seed, SimConfig(duration=args.duration))
    with open(out / "log.jsonl", "w") as fh:
        for m in [config, *log]:
            fh.write(json.dumps(m) + "\n")
    with open(out / "truth.jsonl", "w") as fh:
        for m in truth:
            fh.write(json.dumps(m) + "\n")
    print(f"{out / 'log.jsonl'}\t{len(log)} measurements\n{out / 'truth.jsonl'}\t{len(truth)} poses")
    return 0


def _experiment_rf(args: argparse.Namespace) -> int:
    from cadloc.robot.rf_experiment import ANGLES_DEG, DELAYS_PX, run_rf_experiment, write_plot

    if args.runs < 1:
        raise UsageError("--runs must be at least 1")
    bar = None
    if sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=len(ANGLES_DEG) * len(DELAYS_PX), unit="point", desc="rf", file=sys.stderr)
    res = run_rf_experiment(args.runs, args.seed, progress=bar.update if bar else None)
    if bar:
        bar.close()
    if args.plot:
        write_plot(res, args.plot)
    if args.json:
        json.dump(res, sys.stdout)
        sys.stdout.write("\n")
        return 0
    print(f"RF single-receiver method: {res['runs']} runs per point, seed {res['seed']}, 270 x 270 px maps")
    print(f"{'angle deg':>9} {'delay px':>8} {'sigma_r/R':>10} {'bound':>9} {'median':>9} {'IQR':>19} {'kept':>6}")
    for p in res["points"]:
        iqr = p["iqr_abs"] or [float("nan")] * 2
        print(f"{p['angle_sigma_deg']:9.2f} {p['delay_sigma_px']:8.2f} {p['sigma_r_over_R']:10.5f} "
              f"{p['bound']:9.5f} {p['median_abs']:9.5f} [{iqr[0]:8.5f}, {iqr[1]:8.5f}] {p['kept'] / p['runs']:6.1%}")
    return 0


def _keys_exist(settings) -> bool:
    from cadloc.service.keys import all_keys
    from cadloc.service.storage import Store

    return bool(all_keys(Store(settings)))


def _keys(args: argparse.Namespace) -> int:
    from pathlib import Path

    from cadloc.service.keys import create_key
    from cadloc.service.settings import Settings
    from cadloc.service.storage import Store

    settings = Settings(**({"data_dir": Path(args.data)} if args.data else {}))
    print(create_key(Store(settings), args.scope))
    print("cadloc: the key is shown once; only its hash is stored", file=sys.stderr)
    return 0


def _serve(args: argparse.Namespace) -> int:
    from pathlib import Path

    import uvicorn

    from cadloc.service.app import create_app
    from cadloc.service.settings import Settings

    kw = {"host": args.host, "port": args.port}
    if args.data:
        kw["data_dir"] = Path(args.data)
    settings = Settings(**kw)
    if not _keys_exist(settings) and settings.host not in ("127.0.0.1", "localhost", "::1"):
        raise UsageError(f"refusing to serve on {settings.host} without API keys: create one with "
                         "'cadloc keys create --scope write' or set CADLOC_API_KEYS")
    if not _keys_exist(settings):
        print("cadloc: warning: no API keys configured; the service is open to this machine", file=sys.stderr)
    print(f"cadloc: serving on http://{settings.host}:{settings.port} (docs at /docs), data in {settings.data_dir}",
          file=sys.stderr)
    uvicorn.run(create_app(settings), host=settings.host, port=settings.port, log_level="info")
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

    srv = sub.add_parser("serve", help="run the HTTP service (SQLite in --data, Cranfield preloaded)")
    srv.add_argument("--host", default="127.0.0.1")
    srv.add_argument("--port", type=int, default=8000)
    srv.add_argument("--data", help="data directory (default ~/.local/share/cadloc or CADLOC_DATA_DIR)")
    srv.set_defaults(func=_serve)

    keys = sub.add_parser("keys", help="API keys of the service")
    keys_sub = keys.add_subparsers(dest="keys", required=True)
    kc = keys_sub.add_parser("create", help="create a key (printed once, stored as a hash)")
    kc.add_argument("--scope", choices=["read", "write"], required=True)
    kc.add_argument("--data", help="the service's data directory")
    kc.set_defaults(func=_keys)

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
    er = exp_sub.add_parser("rf", help="the single-receiver RF method's error against noise (Figure 4)")
    er.add_argument("--runs", type=int, default=10000, help="geometries per noise point (default 10000)")
    er.add_argument("--seed", type=int, default=0)
    er.add_argument("--plot", metavar="PNG", help="write the figure here")
    er.add_argument("--json", action="store_true")
    er.set_defaults(func=_experiment_rf)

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

    rob = sub.add_parser("robot", help="mobile-robot localization")
    rob_sub = rob.add_subparsers(dest="robot", required=True)
    rp = rob_sub.add_parser("replay", help="run the localization filter over a measurement log (JSONL)")
    rp.add_argument("log", metavar="LOG.jsonl")
    rp.add_argument("--config", help="RobotConfig JSON (if the log has no config line)")
    rp.add_argument("--json", action="store_true")
    rp.set_defaults(func=_robot_replay)
    re_ = rob_sub.add_parser("evaluate", help="ATE, RPE and NEES of the replayed log against ground truth")
    re_.add_argument("log", metavar="LOG.jsonl")
    re_.add_argument("--truth", required=True, metavar="TRUTH.jsonl", help='lines {"t", "x", "y", "yaw"}')
    re_.add_argument("--config")
    re_.add_argument("--interval", type=float, default=1.0, help="RPE interval in s (default 1)")
    re_.add_argument("--json", action="store_true")
    re_.set_defaults(func=_robot_evaluate)
    rs = rob_sub.add_parser("simulate", help="write a simulated log and its ground truth")
    rs.add_argument("--out", required=True)
    rs.add_argument("--seed", type=int, default=0)
    rs.add_argument("--duration", type=float, default=60.0)
    rs.set_defaults(func=_robot_simulate)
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
    except RobotError as exc:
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
