"""Replay throughput of our localization filter against FilterPy's ExtendedKalmanFilter.

Both run the same model (the same motion and measurement functions and Jacobians, the same dispatch
of the same simulated log, gating off): FilterPy does the predict and update algebra in one, our
PlanarEKF in the other. The trajectories must agree to 1e-6; the figure is measurements per second.
Target: at least 3x FilterPy's throughput. ATE and NEES of the fused run are printed beside.

    .venv/bin/python benchmarks/robot.py [--seed 0] [--duration 60] [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from cadloc.robot.config import parse_config
from cadloc.robot.ekf import PlanarEKF
from cadloc.robot.evaluate import evaluate
from cadloc.robot.kinematics import wrap
from cadloc.robot.localizer import Localizer
from cadloc.robot.simulate import SimConfig, simulate

TARGET = 3.0


class FilterPyEKF(PlanarEKF):
    """Our model, FilterPy's algebra: predict through ExtendedKalmanFilter.predict (F, Q and the
    nonlinear state step), updates through ExtendedKalmanFilter.update (Joseph form, angle residual)."""

    def __init__(self, pose, cov3, noise=None, gate=True):
        from filterpy.kalman import ExtendedKalmanFilter

        super().__init__(pose, cov3, noise, gate=False)
        self.kf = ExtendedKalmanFilter(dim_x=4, dim_z=3)
        self.kf.x, self.kf.P = self.x.copy(), self.P.copy()

    def predict(self, dc, dyaw_wheels, gyro_integral, gyro_dt):
        new, F, Q = self.motion(dc, dyaw_wheels, gyro_integral, gyro_dt)
        self.kf.F, self.kf.Q = F, Q

        def predict_x(u=0):  # FilterPy's hook for a nonlinear state step (it sets kf.x)
            self.kf.x = new

        self.kf.predict_x = predict_x
        self.kf.predict()
        self.x, self.P = self.kf.x, self.kf.P

    def _update(self, source, z, h, H, R, angle_rows=()):
        def residual(a, b):
            d = a - b
            for i in angle_rows:
                d[i] = wrap(d[i])
            return d

        self.kf.update(z, lambda x: H, lambda x: h, R=R, residual=residual)
        self.kf.x[2] = wrap(self.kf.x[2])
        self.x, self.P = self.kf.x, self.kf.P
        self.stats.count(source, True)
        return True


def replay(log, config, cls):
    loc = Localizer(parse_config(config), gate=False, filter_class=cls)
    t0 = time.perf_counter()
    for m in log:
        loc.push(m)
    loc.flush()
    return loc, time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    config, log, truth = simulate(args.seed, SimConfig(duration=args.duration))
    best = {}
    runs = {}
    for name, cls in (("ours", PlanarEKF), ("filterpy", FilterPyEKF)):
        for _ in range(args.repeat):
            loc, dt = replay(log, config, cls)
            best[name] = min(best.get(name, np.inf), dt)
            runs[name] = loc
    a = np.array([[e["x"], e["y"], e["yaw"]] for e in runs["ours"].trajectory])
    b = np.array([[e["x"], e["y"], e["yaw"]] for e in runs["filterpy"].trajectory])
    diff = float(np.abs(a - b).max())
    ours, base = len(log) / best["ours"], len(log) / best["filterpy"]
    ev = evaluate(runs["ours"].trajectory, truth)
    print(f"simulated log: {len(log)} measurements over {args.duration:g} s (seed {args.seed}), gating off")
    print(f"  ours (PlanarEKF)                    {ours:10.0f} measurements/s")
    print(f"  FilterPy ExtendedKalmanFilter       {base:10.0f} measurements/s")
    print(f"  ratio ours / FilterPy               {ours / base:10.2f}   (target {TARGET:g})")
    print(f"  largest trajectory difference       {diff:10.2e}   (must be < 1e-6)")
    print(
        f"  ATE {ev['ate'] * 1e3:.1f} mm, RPE {ev['rpe'] * 1e3:.1f} mm per {ev['rpe_interval']:g} s, "
        f"NEES mean {ev['nees']['mean']:.2f} (3 dof), {ev['nees']['inside_95']:.1%} under the 95% bound"
    )
    print(
        json.dumps(
            {
                "benchmark": "robot",
                "ours": ours,
                "baseline": base,
                "baseline_name": "FilterPy ExtendedKalmanFilter (same model and log)",
                "unit": "measurements/s",
                "ratio": ours / base,
                "target": TARGET,
            }
        )
    )


if __name__ == "__main__":
    main()
