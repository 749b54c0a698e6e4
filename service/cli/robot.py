"""`cadloc robot replay|evaluate|simulate` and `cadloc experiment rf`: mobile-robot localization."""

from __future__ import annotations

import argparse
import json
import sys
from typing import TYPE_CHECKING, Any

from .common import UsageError, read_json

if TYPE_CHECKING:
    from cadloc.robot.localizer import Localizer


def _config(args: argparse.Namespace) -> Any:
    return read_json(args.config, "config") if args.config else None


def _replay(args: argparse.Namespace) -> Localizer:
    from cadloc.robot.bags import is_bag
    from cadloc.robot.log import read_log, replay, replay_bag

    if is_bag(args.log):
        return replay_bag(args.log, _config(args))
    return replay(read_log(args.log), _config(args))


def _robot_replay(args: argparse.Namespace) -> int:
    from pathlib import Path

    if args.out and Path(args.out).exists() and (not Path(args.out).is_dir() or any(Path(args.out).iterdir())):
        raise UsageError(f"{args.out}: exists and is not an empty folder; the bag needs a new one.")
    loc = _replay(args)
    trajectory = loc.trajectory.to_list()
    if args.out:
        from cadloc.robot.bags import write_trajectory_bag

        write_trajectory_bag(args.out, trajectory, loc.events)
    gates = {"accepted": loc.ekf.stats.accepted, "rejected": loc.ekf.stats.rejected}
    if args.json:
        json.dump({"trajectory": trajectory, "gates": gates, "events": loc.events, "status": loc.status}, sys.stdout)
        sys.stdout.write("\n")
    else:
        from .tables import robot_replay_table

        sys.stdout.write(robot_replay_table(trajectory, gates, loc.events))
    if args.out:
        print(
            f"{args.out}\t{len(trajectory)} nav_msgs/Odometry on /cadloc/odometry (map -> base_link)", file=sys.stderr
        )
    return 0


def _robot_evaluate(args: argparse.Namespace) -> int:
    from cadloc.robot.evaluate import evaluate
    from cadloc.robot.log import read_log

    loc = _replay(args)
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
    kidnap = (args.kidnap[0], args.kidnap[1], args.kidnap[2], args.kidnap[3]) if args.kidnap else None
    sim = SimConfig(
        duration=args.duration,
        path=args.path,
        miscalibration=args.miscalibration,
        kidnap=kidnap,
        lidar=args.lidar or args.map is not None,
        map=args.map or "room",
        dynamic_fraction=args.dynamic,
        stops=not args.no_stops,
        markers=not args.no_markers,
    )
    config, log, truth = simulate(args.seed, sim)
    with open(out / "log.jsonl", "w") as fh:
        for m in [config, *log]:
            fh.write(json.dumps(m) + "\n")
    with open(out / "truth.jsonl", "w") as fh:
        for m in truth:
            fh.write(json.dumps(m) + "\n")
    print(f"{out / 'log.jsonl'}\t{len(log)} measurements\n{out / 'truth.jsonl'}\t{len(truth)} poses")
    if args.bag:
        from cadloc.robot.bags import write_measurement_bag

        bag = out / ("log.bag" if args.bag == "ros1" else "bag")
        if bag.exists():
            raise UsageError(f"{bag} exists already")
        ros = write_measurement_bag(bag, log, config, args.bag, "lz4" if args.bag == "ros1" else None)
        doc = {k: v for k, v in config.items() if k != "type"}
        with open(out / "config.json", "w") as fh:
            json.dump({**doc, "ros": ros}, fh)
        print(f"{bag}\t{args.bag} bag\n{out / 'config.json'}\tits RobotConfig with the 'ros' topic map")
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


def register(
    sub: argparse._SubParsersAction[argparse.ArgumentParser],
    experiments: argparse._SubParsersAction[argparse.ArgumentParser],
) -> None:
    er = experiments.add_parser("rf", help="the single-receiver RF method's error against noise (Figure 4)")
    er.add_argument("--runs", type=int, default=10000, help="geometries per noise point (default 10000)")
    er.add_argument("--seed", type=int, default=0)
    er.add_argument("--plot", metavar="PNG", help="write the figure here")
    er.add_argument("--json", action="store_true")
    er.set_defaults(func=_experiment_rf)

    rob = sub.add_parser("robot", help="mobile-robot localization")
    rob_sub = rob.add_subparsers(dest="robot", required=True)
    rp = rob_sub.add_parser("replay", help="run the localization filter over a measurement log (JSONL) or a ROS bag")
    rp.add_argument(
        "log", metavar="LOG.jsonl|BAG", help="a JSONL log, a ROS 1 .bag, or a rosbag2 folder / .db3 / .mcap"
    )
    rp.add_argument("--config", help="RobotConfig JSON (needed for a bag, with its 'ros' topic map)")
    rp.add_argument("--json", action="store_true")
    rp.add_argument("--out", metavar="DIR", help="also write the trajectory as a rosbag2 folder (/cadloc/odometry)")
    rp.set_defaults(func=_robot_replay)
    re_ = rob_sub.add_parser("evaluate", help="ATE, RPE and NEES of the replayed log against ground truth")
    re_.add_argument("log", metavar="LOG.jsonl|BAG")
    re_.add_argument("--truth", required=True, metavar="TRUTH.jsonl", help='lines {"t", "x", "y", "yaw"}')
    re_.add_argument("--config")
    re_.add_argument("--interval", type=float, default=1.0, help="RPE interval in s (default 1)")
    re_.add_argument("--json", action="store_true")
    re_.set_defaults(func=_robot_evaluate)
    rs = rob_sub.add_parser("simulate", help="write a simulated log and its ground truth")
    rs.add_argument("--out", required=True)
    rs.add_argument("--seed", type=int, default=0)
    rs.add_argument("--duration", type=float, default=60.0)
    rs.add_argument("--path", choices=("laps", "straight"), default="laps", help="straight: constant-speed legs")
    rs.add_argument("--miscalibration", type=float, default=1.0, help="factor on the wheel and track errors")
    rs.add_argument("--kidnap", type=float, nargs=4, metavar=("T", "DX", "DY", "DYAW"), help="carry the robot at T")
    rs.add_argument("--lidar", action="store_true", help="scans against the room map")
    rs.add_argument("--map", choices=("room", "symmetric"), help="the map the LiDAR sees (implies --lidar)")
    rs.add_argument("--dynamic", type=float, default=0.0, help="share of beams hitting unmapped people and carts")
    rs.add_argument("--no-stops", action="store_true")
    rs.add_argument("--no-markers", action="store_true")
    rs.add_argument("--bag", choices=("sqlite3", "mcap", "ros1"), help="also write the log as a ROS bag")
    rs.set_defaults(func=_robot_simulate)
