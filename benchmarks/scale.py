"""Correction time against the size of the assembly: generated assemblies of 10, 40, 160 and 1000
instances (tests/alignment/scale.py: stations of pins, plates and a bracket, chains three levels deep,
on one base), corrected with their compiled plans under Table-1 noise.

Each size is compiled, then corrected `--warm` times (the tables of the configurations the draws meet);
then every size is timed over `--runs` further draws, the sizes in turn, run after run (CPU time of
this process; the median and the range are printed), so that a change in the machine's speed falls on
all of them alike. The criteria: the cost grows linearly, t(1000) / t(160) <= 1.3 x 1000 / 160, and a
160-instance assembly is corrected in under 100 ms. The plot goes to `--plot` (PNG).

The contract's last line encodes the linear criterion: `ours` is t(1000), `baseline` the linear
extrapolation from 160 instances with its 30% allowance, 1.3 x (1000 / 160) x t(160), measured in the
same run; a `ratio` (baseline / ours) of at least 1 meets it.

    .venv/bin/python benchmarks/scale.py [--sizes 10 40 160 1000] [--runs 5] [--warm 5] [--plot scale.png]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the test helper that generates them

from cadloc.alignment.experiment import draw_observations  # noqa: E402
from cadloc.alignment.noise import noise_model  # noqa: E402
from cadloc.alignment.options import CorrectionOptions  # noqa: E402
from cadloc.alignment.plan import compile_plan, correct_planned  # noqa: E402
from cadloc.alignment.plots import write_scale_plot  # noqa: E402
from tests.alignment.scale import relative_errors, scale_assembly, scale_features, scale_layout  # noqa: E402

LINEAR_ALLOWANCE = 1.3
BUDGET_160 = 0.1  # s


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", type=int, nargs="+", default=[10, 40, 160, 1000])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--warm", type=int, default=5)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--noise", default="table1")
    ap.add_argument("--plot", default="scale.png")
    args = ap.parse_args()
    import open3d  # noqa: F401  - loaded in the service already

    options = CorrectionOptions(noise=noise_model(args.noise))
    sizes = []  # per size: (n, assembly, instances, plan, the measured draws, first, features)
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.sizes:
            t0 = time.perf_counter()
            feats = scale_features(n, Path(tmp))
            t_features = time.perf_counter() - t0
            instances, _ = scale_layout(n)
            asm = scale_assembly(n)
            draws = draw_observations(instances, "base", args.noise, args.seed, 1 + args.warm + args.runs)
            t0 = time.perf_counter()
            plan = compile_plan(asm, feats, options)
            correct_planned(plan, draws[0])
            t_first = time.perf_counter() - t0
            for obs in draws[1 : 1 + args.warm]:
                correct_planned(plan, obs)
            sizes.append((n, asm, instances, plan, draws[1 + args.warm :], t_first, t_features))
    # The sizes in turn, run after run (10, 40, 160, 1000, 10, ...): a machine whose speed changes from
    # minute to minute then slows every size alike, and the ratios between sizes stay true.
    times: list[list[float]] = [[] for _ in sizes]
    right: list[list[float]] = [[] for _ in sizes]
    for r in range(args.runs):
        for k, (_, asm, instances, plan, measured, _, _) in enumerate(sizes):
            c0 = time.process_time()
            c = correct_planned(plan, measured[r])
            times[k].append(time.process_time() - c0)
            err = relative_errors(asm, instances, c)
            right[k].append(float(np.mean([p < 1e-3 and a < 1e-2 for p, a in err.values()])))
    rows = [
        (n, float(np.median(ts)), min(ts), max(ts), t_first, t_features, float(np.mean(ok)))
        for (n, _, _, _, _, t_first, t_features), ts, ok in zip(sizes, times, right, strict=True)
    ]
    print(f"Generated assemblies, {args.noise} noise, seed {args.seed}: CPU time per correction, {args.runs} runs")
    print("  instances   median ms      range ms        per instance   first (compile incl.)   right")
    for n, med, lo, hi, first, _, share in rows:
        print(
            f"  {n:9d}   {med * 1e3:9.1f}   [{lo * 1e3:7.1f}, {hi * 1e3:7.1f}]   {med / n * 1e3:8.3f} ms"
            f"   {first:8.2f} s              {share:6.1%}"
        )
    by = {r[0]: r[1] for r in rows}
    plot = write_scale_plot(args.sizes, times, args.plot, f"Correction time, {args.noise} noise")
    print(f"  plot: {plot}")
    if 160 in by:
        print(f"  160 instances in {by[160] * 1e3:.1f} ms (target under {BUDGET_160 * 1e3:.0f} ms)")
    if 160 in by and 1000 in by:
        bound = LINEAR_ALLOWANCE * 1000 / 160 * by[160]
        print(f"  t(1000) / t(160) = {by[1000] / by[160]:.2f} (at most {LINEAR_ALLOWANCE * 1000 / 160:.2f} for linear)")
        print(
            json.dumps(
                {
                    "benchmark": "scale",
                    "ours": by[1000],
                    "baseline": bound,
                    "baseline_name": "1.3 x (1000/160) x t(160): linear extrapolation from 160 instances",
                    "unit": "s",
                    "ratio": bound / by[1000],
                    "target": 1.0,
                }
            )
        )


if __name__ == "__main__":
    main()
