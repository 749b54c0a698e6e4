"""AMCL against the correlative scan matcher on the same scans: ATE and scans per second.

The same simulated drive (laps of a rectangle in the room map, LiDAR at 5 Hz, 180 beams, no markers),
with 0% and 30% of the beams on people and carts that are not on the map. Variants: the EKF with
correlative scan-matching fixes (the baseline), AMCL alone with nav2's default parameters, AMCL alone
with lower odometry noise (alphas 0.05: this robot's wheels slip 0.2%), and the EKF taking AMCL's pose
as a fix while its cloud is unimodal. Scans per second count the scan handling alone (matching, or the
particle filter's motion, sensor and resampling steps; an AMCL update skipped under update_min_d counts
as a scan handled), median of --repeat runs with the spread.

    .venv/bin/python benchmarks/amcl.py [--duration 60] [--repeat 3] [--seed 0]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from typing import Any

from cadloc.robot.config import parse_config
from cadloc.robot.evaluate import evaluate
from cadloc.robot.localizer import Localizer
from cadloc.robot.measurements import Scan
from cadloc.robot.simulate import SimConfig, simulate

TUNED = {"alpha1": 0.05, "alpha2": 0.05, "alpha3": 0.05, "alpha4": 0.05}
VARIANTS: list[tuple[str, dict[str, Any]]] = [
    ("EKF + correlative matcher", {}),
    ("AMCL, nav2 defaults", {"localizer": "amcl"}),
    ("AMCL, alphas 0.05", {"localizer": "amcl", "amcl": TUNED}),
    ("EKF + AMCL fixes, alphas 0.05", {"scan_matcher": "amcl", "amcl": TUNED}),
]


class TimedLocalizer(Localizer):
    """A Localizer that adds up the time its scan handling takes."""

    scan_time = 0.0
    scans = 0

    def _scan(self, t: float, m: Scan) -> Any:
        t0 = time.perf_counter()
        try:
            return super()._scan(t, m)
        finally:
            self.scan_time += time.perf_counter() - t0
            self.scans += 1


def run(doc: dict[str, Any], log: list[dict[str, Any]]) -> TimedLocalizer:
    loc = TimedLocalizer(parse_config(doc))
    for m in log:
        loc.push(m)
    loc.flush()
    return loc


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f}; {args.repeat} runs per variant (median, spread min..max)")
    print(
        f"{'beams on unmapped objects / variant':<40} {'ATE m':>8} {'NEES':>7} {'scans/s':>9} {'spread':>17}"
        f" {'filter updates/s':>17}  status"
    )
    figures: dict[str, float] = {}
    for dyn in (0.0, 0.3):
        doc, log, truth = simulate(
            args.seed,
            SimConfig(duration=args.duration, lidar=True, path="straight", markers=False, dynamic_fraction=dyn),
        )
        print(f"{dyn:.0%}")
        for name, change in VARIANTS:
            rates, loc = [], None
            for _ in range(args.repeat):
                loc = run({**doc, **change}, log)
                rates.append(loc.scans / loc.scan_time)
            assert loc is not None
            ev = evaluate(loc.trajectory, truth)
            med = statistics.median(rates)
            figures[f"{dyn}:{name}"] = med
            figures[f"{dyn}:{name}:ate"] = ev["ate"]
            upd = f"{loc.amcl.updates / loc.scan_time:17.1f}" if loc.amcl is not None else f"{med:17.1f}"
            print(
                f"  {name:<38} {ev['ate']:8.3f} {ev['nees']['mean']:7.2f} {med:9.1f} {min(rates):8.1f} .. "
                f"{max(rates):6.1f} {upd}  {loc.status}"
            )
    ours, base = figures["0.3:AMCL, alphas 0.05"], figures["0.3:EKF + correlative matcher"]
    print(
        f"30% dynamic: AMCL (alphas 0.05) ATE {figures['0.3:AMCL, alphas 0.05:ate']:.3f} m at {ours:.1f} scans/s; "
        f"correlative ATE {figures['0.3:EKF + correlative matcher:ate']:.3f} m at {base:.1f} scans/s"
    )
    print(
        json.dumps(
            {
                "benchmark": "amcl",
                "ours": ours,
                "baseline": base,
                "baseline_name": "correlative scan matcher (EKF fixes), same scans, 30% dynamic beams",
                "unit": "scans/s",
                "ratio": ours / base,
                "target": 1.0,
            }
        )
    )


if __name__ == "__main__":
    main()
