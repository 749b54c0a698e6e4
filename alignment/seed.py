"""An Assembly seeded from an assembly STEP's instances: their designed placements become the designed
relative poses (tested first), and, unless given, the sequence is read off the mates at those poses.

A part mounts onto the parts that support it (it rests on their upward faces) and onto the parts whose
pegs its holes go over (or whose holes its holes line up with, the lower first); the base is the part
with the largest volume unless named.
"""

from __future__ import annotations

from collections import defaultdict
from graphlib import CycleError, TopologicalSorter

import numpy as np

from cadloc.cad.model import PartFeatures

from .errors import CyclicSequence, NoPathToBase, UnknownInstance
from .feasibility import SUPPORT_COS
from .frames import compose, inverse
from .mates import Placed, axis_mates, plane_mates
from .model import Assembly
from .parts import PartGeometry


def assembly_from_parts(
    parts: list[PartFeatures],
    base: str | None = None,
    sequence: list[tuple[str, tuple[str, ...]]] | None = None,
    gravity: tuple[float, float, float] = (0.0, 0.0, -1.0),
    max_clearance: float = 2e-3,
    name: str = "assembly",
) -> Assembly:
    """The Assembly of the instances in `parts` (features with their placements), by instance name."""
    names = _unique_names(parts)
    by_name = dict(zip(names, parts, strict=True))
    if base is not None and base not in by_name:
        raise UnknownInstance(f"The base '{base}' is not an instance of the assembly ({', '.join(names)}).")
    up = -np.asarray(gravity, float) / np.linalg.norm(gravity)
    placed = {n: Placed(n, PartGeometry(p), p.placement.rotation, p.placement.position) for n, p in by_name.items()}
    if base is None:
        base = max(
            names,
            key=lambda n: (by_name[n].mass.volume, -float(placed[n].to_world(by_name[n].mass.center_of_mass) @ up)),
        )
    if sequence is None:
        sequence = _infer_sequence(placed, base, up, max_clearance)
    designed = {}
    for part, onto in sequence:
        designed[part] = compose(inverse(by_name[onto[0]].placement), by_name[part].placement)
    return Assembly(
        name, {n: p.id for n, p in by_name.items()}, base, tuple(sequence), by_name[base].placement, -up, designed
    )


def _unique_names(parts: list[PartFeatures]) -> list[str]:
    seen: dict[str, int] = defaultdict(int)
    out = []
    for p in parts:
        seen[p.name] += 1
        out.append(p.name if seen[p.name] == 1 else f"{p.name}#{seen[p.name]}")
    return out


def _infer_sequence(
    placed: dict[str, Placed], base: str, up: np.ndarray, max_clearance: float
) -> list[tuple[str, tuple[str, ...]]]:
    before: dict[str, dict[str, float]] = defaultdict(dict)  # part -> {target: weight}
    names = list(placed)
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            pa, pb = placed[a], placed[b]
            for x, y in ((a, b), (b, a)):
                for m in plane_mates(placed[x], [placed[y]]):
                    if m.kind == "plane" and m.normal @ up >= SUPPORT_COS:
                        before[x][y] = before[x].get(y, 0.0) + 1.0 + m.overlap  # y supports x
            if b in before[a] or a in before[b]:
                continue
            for m in axis_mates(pa, [pb], max_clearance):
                fa = next(f for f in pa.geom.axes if f.id == m.feature)
                fb = next(f for f in pb.geom.axes if f.id == m.target_feature)
                if fa.role == "hole" and fb.role == "peg":
                    before[a][b] = 0.5
                elif fb.role == "hole" and fa.role == "peg":
                    before[b][a] = 0.5
                else:  # two holes lined up: the lower part first
                    ha = float(pa.to_world(pa.geom.com) @ up)
                    hb = float(pb.to_world(pb.geom.com) @ up)
                    before[a if ha > hb else b][b if ha > hb else a] = 0.5
    before.pop(base, None)
    graph = {n: set(before.get(n, {})) for n in names}
    try:
        order = list(TopologicalSorter(graph).static_order())
    except CycleError as e:
        raise CyclicSequence(
            "The mates at the designed placements form a cycle "
            f"({' -> '.join(e.args[1])}); give the sequence explicitly."
        ) from None
    seq = []
    reached = {base}
    for n in order:
        if n == base:
            continue
        onto = sorted(before.get(n, {}), key=lambda t: -before[n][t])
        if not onto or not set(onto) <= reached:
            raise NoPathToBase(
                f"'{n}' touches nothing that leads to the base '{base}' at its designed "
                "placement; give the sequence explicitly."
            )
        reached.add(n)
        seq.append((n, tuple(onto)))
    return seq
