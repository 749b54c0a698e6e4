"""Time to correct the whole Cranfield assembly: ours against CadQuery's assembly solver.

The baseline is what a user of cadquery reaches for: `cq.Assembly.constrain` + `solve`, given the mates
by hand (a Point and an Axis per part, a second Point or an Axis about the spin where the design fixes
it) and the same noisy starting poses we get. It solves them with its numerical optimiser; we choose
the mates ourselves and solve in closed form. Both are judged as the experiment judges: relative to the
part's target, modulo symmetry, outside the free spins. Feature extraction and CAD building are left
out of both timings (done once per product).

    .venv/bin/python benchmarks/alignment.py [--runs 5] [--seed 1] [--noise table1]
"""

from __future__ import annotations

import argparse
import json
import time
from types import SimpleNamespace

import numpy as np

from cadloc.alignment.correction import CorrectionOptions, GeometryCache, correct
from cadloc.alignment.experiment import cranfield_assembly_doc, draw_observations, relative_error
from cadloc.alignment.frames import compose, inverse
from cadloc.alignment.noise import noise_model
from cadloc.cad.cranfield import cranfield_assembly, cranfield_features, cranfield_layout
from cadloc.cad.model import Pose

TARGET = 50.0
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


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--noise", default="table1")
    args = ap.parse_args()
    features = cranfield_features()
    products = cranfield_assembly().products
    instances, sequence = cranfield_layout()
    asm = cranfield_assembly_doc(instances, sequence)
    cache = GeometryCache()
    options = CorrectionOptions(noise=noise_model(args.noise))
    observations = draw_observations(instances, asm.base, args.noise, args.seed, args.runs + 1)
    correct(asm, features, observations[-1], options, cache)  # warm the caches (meshes, scenes)
    t_ours, t_cq, e_ours, e_cq = [], [], [], []
    for obs in observations[:-1]:
        t0 = time.perf_counter()
        c = correct(asm, features, obs, options, cache)
        t_ours.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        solved = cadquery_solve(products, instances, obs)
        t_cq.append(time.perf_counter() - t0)
        e_ours += judge(
            {n: pc.pose for n, pc in c.parts.items()},
            {n: pc.spin_axis for n, pc in c.parts.items() if pc.spin_axis is not None},
            asm,
            features,
            instances,
            cache,
        )
        axes = {n: (solved[n].position, solved[n].rotation.apply(d)) for n, d in FREE.items()}
        e_cq += judge(solved, axes, asm, features, instances, cache)
    ours, base = float(np.median(t_ours)), float(np.median(t_cq))
    print(f"Cranfield assembly, {args.runs} observations ({args.noise} noise, seed {args.seed}), median per assembly")
    print(f"  ours (cadloc.alignment.correct)      {ours * 1e3:10.1f} ms")
    print(f"  cadquery Assembly.constrain + solve   {base * 1e3:10.1f} ms   (mates given by hand)")
    print(f"  ratio cadquery / ours                 {base / ours:10.2f}   (target {TARGET:g})")
    for label, errs in (("ours", e_ours), ("cadquery", e_cq)):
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
            }
        )
    )


if __name__ == "__main__":
    main()
