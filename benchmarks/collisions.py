"""Where the collision tests' time goes when every observation is new, against the same draws again.

The compiled correction caches penetration verdicts by relative pose (`feasibility.Collisions`). Poses
that the base and the discrete hypotheses fix repeat exactly from one observation to the next, but a
free spin takes its observed value, so a part turned about a free line meets a new relative pose at
every new observation, and its tests run in full. This script measures that cost on the Cranfield
assembly: after `--warm` corrections (every table compiled), it corrects `--runs` draws never seen
(fresh, as a cell sends them) and then the same draws again (repeated, what the steady figure of
benchmarks/alignment.py measures), timing every `Collisions.penetrates` call (wall clock, this process)
by pair of parts and by whether its verdict was cached.

    .venv/bin/python benchmarks/collisions.py [--runs 100] [--warm 30] [--seed 1] [--noise table1] [--top 12]

The last line is a JSON object: `ours` is the fresh correction's time, `baseline` the repeated one's,
and `collision_share` the part of the fresh time spent in penetration tests.
"""

from __future__ import annotations

import argparse
import json
import time
from collections import Counter
from collections.abc import Mapping

from cadloc.alignment.experiment import cranfield_assembly_doc, draw_observations
from cadloc.alignment.feasibility import Collisions, CollisionShape, relative_key
from cadloc.alignment.mates import Placed
from cadloc.alignment.model import Observation
from cadloc.alignment.noise import noise_model
from cadloc.alignment.options import CorrectionOptions
from cadloc.alignment.plan import AssemblyPlan, compile_plan, correct_planned
from cadloc.cad.cranfield import cranfield_features, cranfield_layout

Key = tuple[str, str, bool, bool]  # (part tested, part it is tested against, cached, penetrates)


class Timed:
    """`Collisions.penetrates` wrapped: calls and seconds by `Key` (the wrapper's own cost excluded)."""

    def __init__(self) -> None:
        self.calls: Counter[Key] = Counter()
        self.seconds: Counter[Key] = Counter()
        self._inner = Collisions.penetrates

    def __enter__(self) -> Timed:
        inner, calls, seconds = self._inner, self.calls, self.seconds

        def penetrates(
            c: Collisions, a: Placed, sa: CollisionShape, b: Placed, sb: CollisionShape, penetration: float
        ) -> bool:
            cached = (*relative_key(a, sa, b, sb), penetration) in c._verdicts
            t0 = time.perf_counter()
            verdict = inner(c, a, sa, b, sb, penetration)
            key = (a.name, b.name, cached, verdict)
            seconds[key] += time.perf_counter() - t0
            calls[key] += 1
            return verdict

        Collisions.penetrates = penetrates  # type: ignore[method-assign]
        return self

    def __exit__(self, *_: object) -> None:
        Collisions.penetrates = self._inner  # type: ignore[method-assign]


def corrections(plan: AssemblyPlan, draws: list[Mapping[str, Observation]]) -> tuple[float, Timed]:
    """Wall seconds per correction of `draws`, and their penetration tests."""
    with Timed() as timed:
        t0 = time.perf_counter()
        for obs in draws:
            correct_planned(plan, obs)
        per = (time.perf_counter() - t0) / len(draws)
    return per, timed


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=100)
    ap.add_argument("--warm", type=int, default=30)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--noise", default="table1")
    ap.add_argument("--top", type=int, default=12, help="pairs listed, costliest first")
    args = ap.parse_args()
    import open3d  # noqa: F401  - loaded by the service already

    features = cranfield_features()
    instances, sequence = cranfield_layout()
    asm = cranfield_assembly_doc(instances, sequence)
    plan = compile_plan(asm, features, CorrectionOptions(noise=noise_model(args.noise)))
    draws = draw_observations(instances, asm.base, args.noise, args.seed, args.warm + args.runs)
    for obs in draws[: args.warm]:
        correct_planned(plan, obs)
    measured = draws[args.warm :]
    fresh, f = corrections(plan, measured)
    repeated, r = corrections(plan, measured)
    n = len(measured)
    print(f"Cranfield assembly, {args.noise} noise, seed {args.seed}: wall time per correction, {n} draws")
    for label, per, t in (("fresh (never seen)", fresh, f), ("repeated (same draws)", repeated, r)):
        pen = sum(t.seconds.values()) / n
        misses = sum(c for k, c in t.calls.items() if not k[2]) / n
        print(
            f"  {label:<22} {per * 1e3:8.2f} ms; penetration tests {pen * 1e3:6.2f} ms ({pen / per:.0%}),"
            f" {sum(t.calls.values()) / n:.1f} per correction of which {misses:.1f} not cached"
        )
    print(f"  the costliest pairs, fresh draws (per correction; {args.top} of {len(f.seconds)}):")
    for key, s in f.seconds.most_common(args.top):
        a, b, cached, verdict = key
        state = ("cached" if cached else "tested") + (", penetrates" if verdict else ", clear")
        print(f"    {a:<18} against {b:<18} {state:<21} {f.calls[key] / n:6.2f} calls {s / n * 1e3:7.3f} ms")
    share = sum(f.seconds.values()) / n / fresh
    print(
        json.dumps(
            {
                "benchmark": "collisions",
                "ours": fresh,
                "baseline": repeated,
                "baseline_name": "the same draws corrected again (the verdicts of their poses cached)",
                "unit": "s",
                "ratio": repeated / fresh,
                "collision_share": share,
            }
        )
    )


if __name__ == "__main__":
    main()
