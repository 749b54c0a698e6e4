"""Replay throughput of our localization filter against FilterPy's ExtendedKalmanFilter.

Both run the same model through the same Localizer pipeline (validation once into typed records, the
imufusion attitude filter, wheel-aware stationarity, the same dispatch of the same simulated log, gating
off): FilterPy's predict and update algebra in one (F, Q and H as numpy arrays, which is how FilterPy
takes a model), our PlanarEKF (the same equations in scalars, no per-step allocation) in the other. The
trajectories must agree to 1e-9; the figure is measurements per second, median of --repeat runs, with
the spread; the ratio is the median of the paired runs' ratios (the two alternate). Target: at least 3x
FilterPy's throughput. ATE and NEES of the fused run are printed beside.

    .venv/bin/python benchmarks/robot.py [--seed 0] [--duration 60] [--repeat 5]
    .venv/bin/python benchmarks/robot.py --cases [--seeds 3]   # ATE and NEES per case, with and without each piece
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import time
from typing import Any

import numpy as np

from cadloc.robot.config import parse_config
from cadloc.robot.ekf import PlanarEKF, wrap1
from cadloc.robot.evaluate import evaluate
from cadloc.robot.localizer import Localizer
from cadloc.robot.measurements import parse_measurement
from cadloc.robot.simulate import SimConfig, simulate

TARGET = 3.0


class FilterPyEKF(PlanarEKF):
    """Our model, FilterPy's algebra: predict through ExtendedKalmanFilter.predict (F, Q and the
    nonlinear state step), updates through ExtendedKalmanFilter.update (Joseph form, angle residual)."""

    def __init__(self, pose: Any, cov3: Any, noise: Any = None, gate: bool = True) -> None:
        from filterpy.kalman import ExtendedKalmanFilter

        super().__init__(pose, cov3, noise, gate=False)
        self.kf = ExtendedKalmanFilter(dim_x=4, dim_z=3)
        self.kf.x, self.kf.P = self.x.copy(), self.P.copy()
        self._new = self.kf.x

        def predict_x(u: Any = 0) -> None:  # FilterPy's hook for a nonlinear state step
            self.kf.x = self._new

        self.kf.predict_x = predict_x

    def _sync(self) -> None:
        x, P = self.kf.x, self.kf.P
        self.sx, self.sy, self.syaw, self.sb = float(x[0]), float(x[1]), float(x[2]), float(x[3])
        (
            (self.p00, self.p01, self.p02, self.p03),
            (_, self.p11, self.p12, self.p13),
            (_, _, self.p22, self.p23),
            (_, _, _, self.p33),
        ) = P.tolist()

    def predict(self, dx, dy, dyaw, var_dx, var_dy, var_yaw, gyro_dt, walk_dt):  # type: ignore[no-untyped-def]
        x, y, yaw, b = self.kf.x
        h = -gyro_dt
        turn = dyaw + b * h
        mid = yaw + 0.5 * turn
        c, s = math.cos(mid), math.sin(mid)
        a0, a1 = -s * dx - c * dy, c * dx - s * dy
        self._new = np.array([x + c * dx - s * dy, y + s * dx + c * dy, wrap1(yaw + turn), b])
        F = np.array([[1.0, 0.0, a0, a0 * h / 2], [0.0, 1.0, a1, a1 * h / 2], [0.0, 0.0, 1.0, h], [0.0, 0.0, 0.0, 1.0]])
        G = np.array([[c, -s, a0 / 2], [s, c, a1 / 2], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
        Q = G @ np.diag([var_dx, var_dy, var_yaw]) @ G.T
        Q[3, 3] = self.noise.bias_walk * walk_dt
        self.kf.F, self.kf.Q = F, Q
        self.kf.predict()
        self._sync()

    def update(self, source, z, h, H, R, angle_rows=(), gate=None):  # type: ignore[no-untyped-def]
        def residual(a: Any, b: Any) -> Any:
            d = a - b
            for i in angle_rows:
                d[i] = wrap1(float(d[i]))
            return d

        nu = residual(np.asarray(z, float), h)
        S = H @ self.kf.P @ H.T + R
        self.last_nis, self.last_dof = float(nu @ np.linalg.solve(S, nu)), len(nu)
        self.kf.update(np.asarray(z, float), lambda x: H, lambda x: h, R=R, residual=residual)
        self.kf.x[2] = wrap1(float(self.kf.x[2]))
        self._sync()
        self.stats.count(source, True)
        return True

    def update_scalar(self, source, i, z, var, angle=False, gate=None):  # type: ignore[no-untyped-def]
        H = np.zeros((1, 4))
        H[0, i] = 1.0
        return self.update(
            source, np.array([z]), self.kf.x[i : i + 1].copy(), H, np.array([[var]]), (0,) if angle else ()
        )

    def set_state(self, x, P):  # type: ignore[no-untyped-def]
        ok = super().set_state(x, P)
        if ok and hasattr(self, "kf"):
            self.kf.x, self.kf.P = self.x.copy(), self.P.copy()
        return ok


def replay(records: list[Any], config: Any, cls: type[PlanarEKF]) -> tuple[Localizer, float]:
    loc = Localizer(config, gate=False, filter_class=cls)
    t0 = time.perf_counter()
    for r in records:
        loc.push_record(r)
    loc.flush()
    return loc, time.perf_counter() - t0


def _case_runs() -> list[tuple[str, SimConfig, list[tuple[str, dict[str, Any], dict[str, Any]]]]]:
    """(case, simulation, [(variant, config changes, Localizer options)]) for the cases table."""
    from cadloc.robot.attitude import StationaryDetector
    from cadloc.robot.health import DivergencePolicy

    imu_only = {"stationarity": StationaryDetector(require_wheels=False)}
    no_recovery = {"divergence": DivergencePolicy(enabled=False)}
    v1 = {**imu_only, **no_recovery}
    full: dict[str, Any] = {}
    tuned = {"alpha1": 0.05, "alpha2": 0.05, "alpha3": 0.05, "alpha4": 0.05}
    ekf_variants = [
        ("all pieces", {}, full),
        ("IMU-only stationarity", {}, imu_only),
        ("no divergence recovery", {}, no_recovery),
        ("neither (v1)", {}, v1),
    ]
    return [
        ("laps with stops, 60 s (issue 4's drive)", SimConfig(duration=60), ekf_variants),
        (
            "straight legs, constant speed, 3x miscalibration, 180 s",
            SimConfig(duration=180, path="straight", stops=False, miscalibration=3.0),
            ekf_variants,
        ),
        ("straight legs with stops, 180 s", SimConfig(duration=180, path="straight", miscalibration=3.0), ekf_variants),
        (
            "kidnap at 30 s (2.5 m, 115 deg), 90 s",
            SimConfig(duration=90, path="straight", stops=False, kidnap=(30.0, 2.5, -0.3, 2.0)),
            ekf_variants,
        ),
        (
            "LiDAR, 30% beams on people and carts, 60 s",
            SimConfig(duration=60, lidar=True, path="straight", markers=False, dynamic_fraction=0.3),
            [
                ("EKF + correlative matcher", {}, full),
                ("AMCL (nav2 defaults)", {"localizer": "amcl"}, full),
                ("AMCL (alphas 0.05)", {"localizer": "amcl", "amcl": tuned}, full),
                ("EKF + AMCL fixes (alphas 0.05)", {"scan_matcher": "amcl", "amcl": tuned}, full),
            ],
        ),
        (
            "symmetric map, unknown start, 60 s (after 20 s)",
            SimConfig(
                duration=60, lidar=True, map="symmetric", path="straight", markers=False, stops=False, range_max=4.0
            ),
            [
                ("EKF + correlative (global search)", {"unknown": True}, full),
                ("AMCL (nav2 defaults)", {"unknown": True, "localizer": "amcl"}, full),
                ("AMCL (alphas 0.05)", {"unknown": True, "localizer": "amcl", "amcl": tuned}, full),
            ],
        ),
    ]


def cases(seeds: int) -> None:
    print(f"ATE (m), NEES mean (3 dof) and the share of samples under the 95% bound; mean over seeds 0..{seeds - 1}")
    print(f"{'case / variant':<62} {'ATE':>8} {'NEES':>8} {'in 95%':>7} {'rejected':>9} {'stationary':>10}")
    for name, sim, variants in _case_runs():
        print(name)
        for label, change, options in variants:
            rows = []
            for seed in range(seeds):
                doc, log, truth = simulate(seed, sim)
                doc = {**doc, **{k: v for k, v in change.items() if k != "unknown"}}
                skip = 0.0
                if change.get("unknown"):
                    del doc["initial_pose"], doc["initial_covariance"]
                    skip = 20.0
                loc = Localizer(parse_config(doc), **options)
                for m in log:
                    loc.push(m)
                loc.flush()
                ev = evaluate(loc.trajectory, truth, skip=skip)
                rows.append(
                    (
                        ev["ate"],
                        ev["nees"]["mean"],
                        ev["nees"]["inside_95"],
                        sum(loc.stats.rejected.values()),
                        loc.stats.accepted.get("stationary", 0),
                    )
                )
            a = np.array(rows, float)
            print(
                f"  {label:<60} {a[:, 0].mean():8.3f} {a[:, 1].mean():8.2f} {a[:, 2].mean():7.1%} "
                f"{a[:, 3].mean():9.0f} {a[:, 4].mean():10.0f}"
            )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--cases", action="store_true", help="print the ATE and NEES table instead")
    ap.add_argument("--seeds", type=int, default=3)
    args = ap.parse_args()
    if args.cases:
        cases(args.seeds)
        return
    doc, log, truth = simulate(args.seed, SimConfig(duration=args.duration))
    config = parse_config(doc)
    t0 = time.perf_counter()
    records = [parse_measurement(m, config) for m in log]  # the typed edge, once (timed on its own)
    edge = time.perf_counter() - t0
    times: dict[str, list[float]] = {"ours": [], "filterpy": []}
    runs: dict[str, Localizer] = {}
    for _ in range(args.repeat):
        for name, cls in (("ours", PlanarEKF), ("filterpy", FilterPyEKF)):
            loc, dt = replay(records, config, cls)
            times[name].append(dt)
            runs[name] = loc
    a = np.array([[e["x"], e["y"], e["yaw"], *np.ravel(e["covariance"])] for e in runs["ours"].trajectory])
    b = np.array([[e["x"], e["y"], e["yaw"], *np.ravel(e["covariance"])] for e in runs["filterpy"].trajectory])
    diff = float(np.abs(a - b).max())
    med = {k: statistics.median(v) for k, v in times.items()}
    ours, base = len(log) / med["ours"], len(log) / med["filterpy"]
    # the runs alternate (ours, FilterPy, ours, ...): each pair ran under the same load, so the median of the
    # paired ratios is the ratio least moved by the other work on a shared machine
    ratios = sorted(f / o for o, f in zip(times["ours"], times["filterpy"], strict=True))
    ratio = statistics.median(ratios)
    best = min(times["filterpy"]) / min(times["ours"])
    ev = evaluate(runs["ours"].trajectory, truth)
    print(f"simulated log: {len(log)} measurements over {args.duration:g} s (seed {args.seed}), gating off")
    print(f"  load average {os.getloadavg()[0]:.2f}, {args.repeat} runs each (median; spread min..max)")
    print(f"  typed edge (parse_measurement, once)  {len(log) / edge:10.0f} measurements/s")
    for name, label in (("ours", "ours (PlanarEKF)"), ("filterpy", "FilterPy ExtendedKalmanFilter")):
        lo, hi = len(log) / max(times[name]), len(log) / min(times[name])
        print(f"  {label:<36} {len(log) / med[name]:10.0f} measurements/s  ({lo:.0f} .. {hi:.0f})")
    print(
        f"  ratio ours / FilterPy               {ratio:10.2f}   (median of paired runs, spread "
        f"{ratios[0]:.2f} .. {ratios[-1]:.2f}; of the medians {ours / base:.2f}; best of each {best:.2f}; "
        f"target {TARGET:g})"
    )
    print(f"  largest trajectory difference       {diff:10.2e}   (state and covariance; must be < 1e-9)")
    print(
        f"  ATE {ev['ate'] * 1e3:.1f} mm, RPE {ev['rpe'] * 1e3:.1f} mm per {ev['rpe_interval']:g} s, "
        f"NEES mean {ev['nees']['mean']:.2f} (3 dof), {ev['nees']['inside_95']:.1%} under the 95% bound"
    )
    if diff > 1e-9:
        raise SystemExit(f"the trajectories differ by {diff:.3g}")
    print(
        json.dumps(
            {
                "benchmark": "robot",
                "ours": ours,
                "baseline": base,
                "baseline_name": "FilterPy ExtendedKalmanFilter (same model, pipeline and log)",
                "unit": "measurements/s",
                "ratio": ratio,
                "target": TARGET,
            }
        )
    )


if __name__ == "__main__":
    main()
