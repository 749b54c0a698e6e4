"""The bounds the compiled insertion-path and collision tests ask first: the sweep's intervals hold every
pose where the boxes and spheres meet, the near rows are exactly the parts whose boxes and spheres meet,
and a way the bounds find clear is one the sweep finds clear."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from cadloc.alignment.feasibility import (
    Collisions,
    CollisionShape,
    insertion_axes,
    near_rows,
    path_blocked,
    path_reach,
    sweep_clear,
    sweep_spans,
    world_box,
)
from cadloc.alignment.mates import Placed, axis_mates, plane_mates
from cadloc.alignment.options import CorrectionOptions
from cadloc.alignment.parts import PartGeometry
from cadloc.cad.cranfield import cranfield_layout

NAMES = ("face_plate", "shaft", "pendulum", "square_peg", "round_peg", "separator")


def _arrays(placed: list[Placed], shapes: dict[str, CollisionShape]):
    """The bounds as the run keeps them: box corners as (3, n) rows, sphere centres (n, 3), radii (n,)."""
    boxes = [world_box(p, shapes[p.geom.id]) for p in placed]
    lo = np.array([b[0] for b in boxes]).T.reshape(3, -1)
    hi = np.array([b[1] for b in boxes]).T.reshape(3, -1)
    centres = np.array([p.world_com for p in placed]).reshape(-1, 3)
    return (lo, hi), (centres, np.array([p.geom.radius for p in placed]))


def _meet(a: Placed, sa: CollisionShape, b: Placed, sb: CollisionShape) -> bool:
    """Whether the world boxes and the bounding spheres of the two parts both overlap."""
    (al, ah), (bl, bh) = world_box(a, sa), world_box(b, sb)
    boxes = all(x <= y and z <= w for x, y, z, w in zip(bl, ah, al, bh, strict=True))
    return boxes and float(np.linalg.norm(a.world_com - b.world_com)) <= a.geom.radius + b.geom.radius


def _random_scene(cranfield_features, rng, n: int = 8):
    geoms = {k: PartGeometry(cranfield_features[k]) for k in NAMES}
    shapes = {g.id: CollisionShape(g) for g in geoms.values()}
    placed = [
        Placed(f"p{k}", geoms[rng.choice(NAMES)], Rotation.random(random_state=rng), rng.normal(0, 0.08, 3))
        for k in range(n)
    ]
    return geoms, shapes, placed


def test_the_sweep_intervals_hold_every_pose_where_boxes_and_spheres_meet(cranfield_features):
    rng = np.random.default_rng(5)
    met = 0
    for _ in range(20):
        geoms, shapes, placed = _random_scene(cranfield_features, rng)
        g = geoms[rng.choice(NAMES)]
        part = Placed("part", g, Rotation.random(random_state=rng), rng.normal(0, 0.08, 3))
        u = rng.normal(size=3) if rng.uniform() < 0.5 else np.eye(3)[rng.integers(3)]  # also along world axes
        u = u / np.linalg.norm(u)
        boxes, spheres = _arrays(placed, shapes)
        spans = {
            r: (lo, hi)
            for r, lo, hi in sweep_spans(world_box(part, shapes[g.id]), (part.world_com, g.radius), u, boxes, spheres)
        }
        for t in np.linspace(-0.4, 0.4, 161):
            moved = Placed("part", g, part.rotation, part.position + t * u)
            for r, o in enumerate(placed):
                if _meet(moved, shapes[g.id], o, shapes[o.geom.id]):
                    met += 1
                    assert r in spans and spans[r][0] <= t <= spans[r][1], (r, t, spans.get(r))
    assert met > 100  # the sweeps do meet parts


def test_the_near_rows_are_the_parts_whose_boxes_and_spheres_meet(cranfield_features):
    rng = np.random.default_rng(6)
    found = 0
    for _ in range(40):
        geoms, shapes, placed = _random_scene(cranfield_features, rng, 12)
        g = geoms[rng.choice(NAMES)]
        part = Placed("part", g, Rotation.random(random_state=rng), rng.normal(0, 0.08, 3))
        boxes, spheres = _arrays(placed, shapes)
        rows = near_rows(world_box(part, shapes[g.id]), (part.world_com, g.radius), boxes, spheres).tolist()
        want = [r for r, o in enumerate(placed) if _meet(part, shapes[g.id], o, shapes[o.geom.id])]
        assert rows == want
        found += len(rows)
    assert 0 < found < 40 * 12


def test_a_way_the_bounds_find_clear_is_clear_and_the_reach_filter_keeps_the_answer(cranfield_features):
    """A pendulum slid onto the shaft (a free spin about the axis) and a peg into the bottom plate, with
    stray parts around the axis: where `sweep_clear` says so the sweep finds the way clear, and the sweep
    among the parts `path_reach` keeps gives the sweep's answer among all."""
    options = CorrectionOptions()
    pen = options.penetration
    geoms = {k: PartGeometry(cranfield_features[k]) for k in NAMES}
    shapes = {g.id: CollisionShape(g) for g in geoms.values()}
    design = {name: (product, pose) for name, product, pose in cranfield_layout()[0]}

    def placed_as(name: str, shift=(0.0, 0.0, 0.0)) -> Placed:
        product, pose = design[name]
        return Placed(name, geoms[product], pose.rotation, pose.position + np.asarray(shift))

    fast = Collisions()

    def penetrates(a: Placed, b: Placed) -> bool:
        return fast.penetrates(a, shapes[a.geom.id], b, shapes[b.geom.id], pen)

    rng = np.random.default_rng(8)
    outcomes = set()
    for k in range(40):
        name, onto = ("pendulum", ["shaft", "plate_bottom"]) if k % 2 else ("round_peg_left", ["plate_bottom"])
        part = placed_as(name)
        targets = [placed_as(t) for t in onto]
        strays = [
            Placed(
                f"stray{j}",
                geoms[rng.choice(NAMES)],
                Rotation.random(random_state=rng),
                part.world_com + rng.normal(0, 0.06, 3),
            )
            for j in range(3)
        ]
        mates = plane_mates(part, targets) + axis_mates(part, targets, options.max_clearance)
        axes = insertion_axes(part, mates, targets)
        assert axes, name
        line = mates[[m.line is not None for m in mates].index(True)].line if name == "pendulum" else None
        everything = targets + strays
        boxes, spheres = _arrays(everything, shapes)
        rows = {p.name: r for r, p in enumerate(everything)}
        clear = sweep_clear(part, world_box(part, shapes[part.geom.id]), axes, rows, boxes, spheres)
        answer = path_blocked(part, mates, targets, strays, penetrates, line)
        assert not clear or answer == "", (k, answer)
        reach = path_reach(part, mates, targets, spheres[0][len(targets) :], spheres[1][len(targets) :], line)
        kept = [o for o, r in zip(strays, reach.tolist(), strict=True) if r]
        assert path_blocked(part, mates, targets, kept, penetrates, line, axes) == answer
        outcomes.add((clear, answer == ""))
    assert (True, True) in outcomes and (False, False) in outcomes  # both bounds' answers, a way blocked
