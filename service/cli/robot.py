"""`cadloc robot replay|evaluate|simulate` and `cadloc experiment rf`: mobile-robot localization."""

from __future__ import annotations

import argparse
import json
import sys

from .common import UsageError, read_json


def _config(args: argparse.Namespace):
    return read_json(args.config, "config") if args.config else None


def _robot_replay(args: argparse.Namespace) -> int:
    from cadloc.robot.log import read_log, replay

    loc = replay(read_log(args.log), _config(args))
    if args.json:
        json.dump(
            {
                "trajectory": loc.trajectory,
                "gates": {"accepted": loc.ekf.stats.accepted, "rejected": loc.ekf.stats.rejected},
            },
            sys.stdout,
        )
        sys.stdout.write("\n")
    else:
        from .tables import trajectory_table

        sys.stdout.write(trajectory_table(loc.trajectory, loc.ekf.stats.accepted, loc.ekf.stats.rejected))
    return 0


def _robot_evaluate(args: argparse.Namespace) -> int:
    from cadloc.robot.evaluate import evaluate
    from cadloc.robot.log import read_log, replay

    loc = replay(read_log(args.log), _config(args))
    truth = [m for _, m in read_log(args.truth)]
    res = evaluate(loc.trajectory, truth, interval=args.interval)
    if args.json:
        json.dump(res, sys.stdout)
        sys.stdout.write("\n")
    else:
        from .tables import evaluation_table

        sys.stdout.write(evaluation_table(res, args.interval))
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
    from cadloc.robot.plots import write_plot
    from cadloc.robot.rf_experiment import ANGLES_DEG, DELAYS_PX, run_rf_experiment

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
    else:
        from .tables import rf_table

        sys.stdout.write(rf_table(res))
    return 0


def register(sub: argparse._SubParsersAction, experiments: argparse._SubParsersAction) -> None:
    er = experiments.add_parser("rf", help="the single-receiver RF method's error against noise (Figure 4)")
    er.add_argument("--runs", type=int, default=10000, help="geometries per noise point (default 10000)")
    er.add_argument("--seed", type=int, default=0)
    er.add_argument("--plot", metavar="PNG", help="write the figure here")
    er.add_argument("--json", action="store_true")
    er.set_defaults(func=_experiment_rf)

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
