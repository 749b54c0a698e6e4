"""Time to correct the whole Cranfield assembly: ours against CadQuery's assembly solver.

The baseline is what a user of cadquery reaches for: `cq.Assembly.constrain` + `solve`, given the mates
by hand (a Point and an Axis per part, a second Point or an Axis about the spin where the design fixes
it) and the same noisy starting poses we get. It solves them with its numerical optimiser; we choose
the mates ourselves and solve in closed form. Both are judged as the experiment judges: relative to the
part's target, modulo symmetry, outside the free spins. Feature extraction and CAD building are left
out of both timings (done once per product).

Also measured in the same run:
- the first correction of a new assembly, its compilation included (open3d already loaded, as in the
  service), and the size of the compiled plan as bytes;
- the reference path (`alignment.reference`, every hypothesis regenerated per correction) on the
  same observations;
- in-process throughput: corrections per second with one compiled plan, one process (the figure
  benchmarks/service.py puts the service's beside).

Warm timings are medians over `--runs` observations (CPU time of this process, so that other work on
the machine counts less; wall time is printed too), after `--warm` corrections that compile the
configurations the draws meet. CadQuery solves `--cadquery-runs` of the same observations, each right
after ours, spread over the run, so that a change in the machine's speed falls on both alike. Some
measured draws still meet new configurations (compiled then), so the steady figure runs the same draws
`--repeats` times more and takes the fastest batch's mean: every configuration compiled, and the least
disturbed by a machine whose speed varies from minute to minute.

    .venv/bin/python benchmarks/alignment.py [--runs 30] [--warm 30] [--repeats 3] [--seed 1] [--noise table1]
"""

from __future__ import annotations

import argparse
import json
import time
from types import SimpleNamespace

import numpy as np

from cadloc.alignment import reference
from cadloc.alignment.correction import PlanCache
from cadloc.alignment.experiment import cranfield_assembly_doc, draw_observations, relative_error
from cadloc.alignment.frames import compose, inverse
from cadloc.alignment.noise import noise_model
from cadloc.alignment.options import CorrectionOptions
from cadloc.alignment.plan import compile_plan, correct_planned
from cadloc.cad.cranfield import cranfield_assembly, cranfield_features, cranfield_layout
from cadloc.cad.model import Pose

TARGET = 20.0  # the target (warm correction / cadquery's solve); 50 is the aim
# the free spin of each part (an axis through its origin, part frame), as the design leaves it
FREE = {
    "round_peg_left": (0, 0, 1),
    "round_peg_right": (0, 0, 1),
    "shaft": (0, 0, 1),
    "pendulum": (0, 0, 1),
    "pendulum_head": (0, 0, 1),
}


def _location(pose: Pose):
    import cadquery as cq
    from OCP.gp import gp_Trsf

    m = pose.matrix()
    m[:3, 3] *= 1e3  # cadquery works in the STEP's millimetres
    trsf = gp_Trsf()
    trsf.SetValues(*[float(m[i, j]) for i in range(3) for j in range(4)])
    return cq.Location(trsf)


def _pose(loc) -> Pose:
    trsf = loc.wrapped.Transformation()
    m = np.eye(4)
    for i in range(3):
        for j in range(4):
            m[i, j] = trsf.Value(i + 1, j + 1)
    m[:3, 3] *= 1e-3
    return Pose.from_matrix(m)


def cadquery_solve(products, instances, obs) -> dict[str, Pose]:
    """The whole assembly with cq.Assembly's solver from the observed poses; poses in metres."""
    import cadquery as cq

    V = lambda *p: cq.Vertex.makeVertex(*p)  # noqa: E731
    L = lambda p, d: cq.Edge.makeLine(cq.Vector(*p), cq.Vector(*np.add(p, d)))  # noqa: E731
    assy = cq.Assembly(name="cranfield")
    for name, product, _ in instances:
        assy.add(cq.Shape.cast(products[product]), name=name, loc=_location(obs[name].pose))
    assy.constrain("plate_bottom", "Fixed")
    z, x, y = (0, 0, 1), (1, 0, 0), (0, 1, 0)
    holes = {
        "round_peg_left": (-84.16, 104.38),
        "round_peg_right": (84.16, 104.38),
        "square_peg_left": (-54, -55),
        "square_peg_right": (54, -55),
        "shaft": (0, 20),
    }
    for peg, (hx, hy) in holes.items():
        assy.constrain(peg, V(0, 0, 30), "plate_bottom", V(hx, hy, 30), "Point")
        assy.constrain(peg, L((0, 0, 0), z), "plate_bottom", L((hx, hy, 0), z), "Axis", param=0)
        if peg.startswith("square"):
            assy.constrain(peg, L((0, 0, 0), x), "plate_bottom", L((hx, hy, 0), x), "Axis", param=0)
    for sx in (-54, 54):
        assy.constrain("separator", V(sx, 0, 0), "plate_bottom", V(sx, -55, 30), "Point")
    assy.constrain("separator", L((0, 0, 0), z), "plate_bottom", L((0, 0, 0), z), "Axis", param=0)
    assy.constrain("pendulum", V(0, 0, 0), "shaft", V(0, 0, 30), "Point")
    assy.constrain("pendulum", L((0, 0, 0), z), "shaft", L((0, 0, 0), z), "Axis", param=0)
    assy.constrain("pendulum", L((0, 0, 0), x), "shaft", L((0, 0, 0), x), "Axis", param=0)
    for peg, px in (("round_peg_left", -84.16), ("round_peg_right", 84.16)):
        assy.constrain("plate_top", V(px, 104.38, 0), peg, V(0, 0, 60), "Point")
    assy.constrain("plate_top", L((0, 0, 0), z), "shaft", L((0, 0, 0), z), "Axis", param=0)
    assy.constrain("pendulum_head", V(0, 0, 0), "pendulum", V(0, 160, 15), "Point")
    assy.constrain("pendulum_head", L((0, 0, 0), z), "pendulum", L((0, 0, 0), y), "Axis", param=0)
    assy.solve()
    return {name: _pose(assy.objects[name].loc) for name, _, _ in instances}


def judge(poses: dict[str, Pose], spin_axes: dict, asm, features, instances, cache) -> list[tuple]:
    truth = {n: p for n, _, p in instances}
    errs = []
    for name, part in asm.parts.items():
        if name == asm.base:
            continue
        t0 = asm.targets(name)[0]
        pc = SimpleNamespace(pose=poses[name], spin_axis=spin_axes.get(name))
        tc = SimpleNamespace(pose=poses[t0], spin_axis=spin_axes.get(t0))
        true_rel = compose(inverse(truth[t0]), truth[name])
        e = relative_error(pc, tc, true_rel, cache.get(features[part]), cache.get(features[asm.parts[t0]]))
        errs.append((name, e.position, e.angle))
    return errs


def _median_spread(values: list[float]) -> tuple[float, float, float]:
    v = np.asarray(values)
    return float(np.median(v)), float(v.min()), float(v.max())


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=30)
    ap.add_argument("--warm", type=int, default=30)
    ap.add_argument("--reference-runs", type=int, default=3)
    ap.add_argument("--cadquery-runs", type=int, default=5)
    ap.add_argument("--repeats", type=int, default=3, help="batches of the measured draws for the steady figure")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--noise", default="table1")
    args = ap.parse_args()
    import open3d  # noqa: F401  - loaded by the service already; its import alone takes about 2 s

    features = cranfield_features()
    products = cranfield_assembly().products
    instances, sequence = cranfield_layout()
    asm = cranfield_assembly_doc(instances, sequence)
    options = CorrectionOptions(noise=noise_model(args.noise))
    draws = draw_observations(instances, asm.base, args.noise, args.seed, args.warm + args.runs + 1)
    first, warm, measured = draws[0], draws[1 : args.warm + 1], draws[args.warm + 1 :]

    t0, c0 = time.perf_counter(), time.process_time()
    plan = compile_plan(asm, features, options)
    t_compile = time.perf_counter() - t0
    correct_planned(plan, first)
    t_first, c_first = time.perf_counter() - t0, time.process_time() - c0
    size = len(plan.to_bytes())
    for obs in warm:
        correct_planned(plan, obs)
    cpu, wall, results = [], [], []
    # CadQuery solves some of the same draws, each right after ours, spread over the run: a machine whose
    # speed changes from minute to minute slows both alike
    step = max(1, len(measured) // max(1, args.cadquery_runs))
    solve_at = set(range(0, len(measured), step)[: args.cadquery_runs])
    t_cq, solved_cq = [], []
    cadquery_solve(products, instances, first)  # its first solve sets itself up (about 1 s): not timed
    for i, obs in enumerate(measured):
        w0, c0 = time.perf_counter(), time.process_time()
        results.append(correct_planned(plan, obs))
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - w0)
        if i in solve_at:
            c0 = time.process_time()
            solved_cq.append(cadquery_solve(products, instances, obs))
            t_cq.append(time.process_time() - c0)
    batches = []  # the same draws again: the fastest batch's mean, once their configurations are all compiled
    for _ in range(args.repeats):
        c0 = time.process_time()
        for obs in measured:
            correct_planned(plan, obs)
        batches.append((time.process_time() - c0) / len(measured))
    steady = min(batches)
    t0, n = time.perf_counter(), 0
    while n < len(measured) or time.perf_counter() - t0 < 3.0:  # in-process throughput
        correct_planned(plan, measured[n % len(measured)])
        n += 1
    rate = n / (time.perf_counter() - t0)

    cache = reference.ReferenceCache()
    reference.correct(asm, features, first, options, cache)  # its meshes and scenes
    t_ref = []
    for obs in measured[: args.reference_runs]:
        c0 = time.process_time()
        reference.correct(asm, features, obs, options, cache)
        t_ref.append(time.process_time() - c0)

    geoms = PlanCache()
    e_ours, e_cq = [], []
    for c in results:
        e_ours += judge(
            {nm: pc.pose for nm, pc in c.parts.items()},
            {nm: pc.spin_axis for nm, pc in c.parts.items() if pc.spin_axis is not None},
            asm,
            features,
            instances,
            geoms,
        )
    for solved in solved_cq:
        axes = {nm: (solved[nm].position, solved[nm].rotation.apply(d)) for nm, d in FREE.items()}
        e_cq += judge(solved, axes, asm, features, instances, geoms)

    ours, lo, hi = _median_spread(cpu)
    wall_med = float(np.median(wall))
    base, blo, bhi = _median_spread(t_cq)
    ref, rlo, rhi = _median_spread(t_ref)
    print(f"Cranfield assembly, {args.noise} noise, seed {args.seed}: CPU time per whole-assembly correction")
    print(
        f"  compiled (correct_planned), warm   {ours * 1e3:9.2f} ms  [{lo * 1e3:.2f}, {hi * 1e3:.2f}], {len(cpu)} runs"
    )
    print(f"                              wall     {wall_med * 1e3:9.2f} ms (median)")
    print(
        f"  steady (same draws again)            {steady * 1e3:9.2f} ms  CPU, fastest of {len(batches)} batches' means"
    )
    print(
        f"  first correction, compilation incl.  {t_first * 1e3:9.1f} ms wall, {c_first * 1e3:.1f} ms CPU"
        f"  (compile_plan {t_compile * 1e3:.1f} ms wall; target < 1000 ms)"
    )
    print(f"  compiled plan as bytes               {size / 1024:9.1f} KiB")
    print(f"  in-process throughput, one plan      {rate:9.1f} corrections/s")
    print(
        f"  reference (alignment.reference)  {ref * 1e3:9.1f} ms  [{rlo * 1e3:.1f}, {rhi * 1e3:.1f}], {len(t_ref)} runs"
    )
    print(
        f"  cadquery Assembly.constrain+solve  {base * 1e3:9.1f} ms  [{blo * 1e3:.1f}, {bhi * 1e3:.1f}], mates by hand"
    )
    print(f"  ratio cadquery / compiled            {base / ours:9.2f}   (target {TARGET:g}, aim 50)")
    print(f"  ratio cadquery / steady              {base / steady:9.2f}   (the target is on the ratio above)")
    print(f"  ratio reference / compiled           {ref / ours:9.2f}")
    for label, errs in (("compiled", e_ours), ("cadquery", e_cq)):
        pos = np.array([e[1] for e in errs])
        ang = np.array([e[2] for e in errs])
        print(
            f"  {label:<9} error relative to target: position median {np.median(pos):.3g} m, max {pos.max():.3g} m;"
            f" angle median {np.median(ang):.3g} rad, max {ang.max():.3g} rad"
        )
    print(
        json.dumps(
            {
                "benchmark": "alignment",
                "ours": ours,
                "baseline": base,
                "baseline_name": "cadquery Assembly.constrain+solve (mates by hand)",
                "unit": "s",
                "ratio": base / ours,
                "target": TARGET,
                "first_correction_s": t_first,
                "first_correction_cpu_s": c_first,
                "steady_s": steady,
            }
        )
    )


if __name__ == "__main__":
    main()
