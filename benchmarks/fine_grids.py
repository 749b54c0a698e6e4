"""What the fine distance grids save a warm process, against the coarse grid alone, in the same process.

`feasibility.CollisionShape` refines a coarse cell of its distance grid into cells of at most
`FINE_CELL` once the samples it leaves unsure have cost the mesh as much as the refinement would (see
docs/correction.md). The gain shows once a process has met its assembly's contacts a few hundred
times, as a cell controller's worker has: so this script corrects `--warm` new Cranfield draws first,
then alternates batches of `--batch` new draws with the fine grids and with the coarse grid alone
(`FINE_CELL` set to 1 m: one fine cell per coarse cell, the path before the fine grids), for
`--pairs` pairs, the order swapped every other pair so that a change in the machine's speed falls on
both alike. Every draw is new (no verdict is cached across the two). CPU time of this process per
correction; the mesh queries (`Collisions.tests`) are counted per mode.

    .venv/bin/python benchmarks/fine_grids.py [--warm 300] [--batch 50] [--pairs 10] [--seed 7]

The last line is a JSON object: `ours` the median batch with the fine grids, `baseline` the median batch
with the coarse grid alone; `ratio` is baseline / ours (above 1: the fine grids save time).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from cadloc.alignment import feasibility
from cadloc.alignment.checks import COLLISIONS
from cadloc.alignment.experiment import cranfield_assembly_doc, draw_observations
from cadloc.alignment.noise import noise_model
from cadloc.alignment.options import CorrectionOptions
from cadloc.alignment.plan import compile_plan, correct_planned
from cadloc.cad.cranfield import cranfield_features, cranfield_layout

COARSE_ONLY = 1.0  # m: a fine cell larger than any coarse cell, so none is refined


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--warm", type=int, default=300)
    ap.add_argument("--batch", type=int, default=50)
    ap.add_argument("--pairs", type=int, default=10)
    ap.add_argument("--seed", type=int, default=7)
    args = ap.parse_args()
    import open3d  # noqa: F401  - loaded by the service already

    fine_cell = feasibility.FINE_CELL
    features = cranfield_features()
    instances, sequence = cranfield_layout()
    asm = cranfield_assembly_doc(instances, sequence)
    plan = compile_plan(asm, features, CorrectionOptions(noise=noise_model("table1")))
    draws = draw_observations(instances, asm.base, "table1", args.seed, args.warm + 2 * args.pairs * args.batch)
    for obs in draws[: args.warm]:
        correct_planned(plan, obs)
    times: dict[str, list[float]] = {"fine": [], "coarse": []}
    queries = {"fine": 0, "coarse": 0}
    at = args.warm
    try:
        for k in range(args.pairs):
            for mode in ("fine", "coarse") if k % 2 == 0 else ("coarse", "fine"):
                feasibility.FINE_CELL = fine_cell if mode == "fine" else COARSE_ONLY
                tests, c0 = COLLISIONS.tests, time.process_time()
                for obs in draws[at : at + args.batch]:
                    correct_planned(plan, obs)
                times[mode].append((time.process_time() - c0) / args.batch)
                queries[mode] += COLLISIONS.tests - tests
                at += args.batch
    finally:
        feasibility.FINE_CELL = fine_cell
    refined = sum(len(s._fine[1]) for s in plan.shapes.values() if s._fine is not None)
    n = args.pairs * args.batch
    ours, base = float(np.median(times["fine"])), float(np.median(times["coarse"]))
    ratios = np.array(times["coarse"]) / np.array(times["fine"])
    print(f"Cranfield, table1 noise, seed {args.seed}: {args.warm} new draws first, then {args.pairs} pairs of")
    print(f"{args.batch} new draws each way; CPU time per correction")
    for mode in ("fine", "coarse"):
        print(
            f"  {mode:<7} median {float(np.median(times[mode])) * 1e3:7.2f} ms   batches "
            + " ".join(f"{t * 1e3:.1f}" for t in times[mode])
            + f"   mesh queries {queries[mode] / n:.2f} per correction"
        )
    print(
        f"  coarse / fine per pair: median {float(np.median(ratios)):.3f},"
        f" range [{ratios.min():.3f}, {ratios.max():.3f}]"
    )
    print(f"  coarse cells refined in all: {refined}")
    print(
        json.dumps(
            {
                "benchmark": "fine_grids",
                "ours": ours,
                "baseline": base,
                "baseline_name": "the coarse distance grid alone (FINE_CELL = 1 m), same process, alternating batches",
                "unit": "s",
                "ratio": base / ours,
                "pair_ratio_median": float(np.median(ratios)),
                "mesh_queries_fine": queries["fine"] / n,
                "mesh_queries_coarse": queries["coarse"] / n,
                "cells_refined": refined,
            }
        )
    )


if __name__ == "__main__":
    main()
