"""What mounts onto what, read off an assembly's instances at their designed placements.

A part mounts onto the parts that constrain it there: plane contacts of any direction (a face on a
face), and coaxial fits of any direction (a peg or shank in a hole, a hole over a peg, rod or bolt, at
any clearance up to `max_clearance`, zero included: a fastener drawn at its nominal size), plus holes
lined up with holes. Gravity orders the candidates and decides support; it does not decide who
constrains whom.

The sequence is grown from the base: a part can be placed once it is *held* by parts already placed (it rests
on an upward face of one, is fitted on a peg or in a hole of one, in any direction, or is clamped between two
opposite faces) and every part it rests on is placed. Among the parts that can be placed, the one held most
firmly goes first (a fit and a support > a support or a clamp > a fit alone: what stands on its own before
what hangs on it), then one whose holes no unplaced part's peg is to go through (the pegs stand before the
plate that goes over them), then the one most constrained by what is placed (the share of the parts it touches
that are placed), then the lower one (along gravity), then file order. So a bolt waits for the bracket its
head rests on; it goes through the bracket and the plate and mounts on that stack; a nut, fitted on the bolt
or rod whose end it sits on, comes after it.

A part's targets are the placed parts that constrain it, in this order: a fit and a support, a fit, a
support, any other face contact, lined-up holes; ties by contact area, then file order. The first target
is the frame of its relative pose: a nut's is its bolt or rod, never the face it is tightened against;
that face comes next (it is what seats the nut along the bolt). World frame, metres.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import NoPathToBase
from .feasibility import SUPPORT_COS
from .mates import Placed, axis_mates, plane_mates

Sequence_ = list[tuple[str, tuple[str, ...]]]

_COS_OPPOSITE = float(np.cos(np.deg2rad(1.0)))
REACH_SLACK = 1e-3  # m: parts whose bounding spheres are further apart than this are not tested


@dataclass
class Relation:
    """How `part` is constrained by `other` at their designed placements."""

    fit: bool = False  # a peg of one in a hole of the other (either way round)
    hosts: bool = False  # other's peg is in a hole of part
    lined: bool = False  # a hole of one lined up with a hole of the other
    support: bool = False  # part rests on an upward face of other
    contact: bool = False  # any face contact
    area: float = 0.0  # m^2 of face contact
    normals: list[np.ndarray] = field(default_factory=list)  # other's contact normals (towards part)

    @property
    def any(self) -> bool:
        return self.fit or self.lined or self.contact

    def rank(self) -> int:
        """Lower is stronger: fit and support, fit, support, contact, lined."""
        if self.fit and self.support:
            return 0
        if self.fit:
            return 1
        if self.support:
            return 2
        return 3 if self.contact else 4


def relations(placed: dict[str, Placed], up: np.ndarray, max_clearance: float) -> dict[str, dict[str, Relation]]:
    """relations[a][b]: how a is constrained by b (only pairs that touch)."""
    names = list(placed)
    out: dict[str, dict[str, Relation]] = {n: {} for n in names}
    centre = {n: placed[n].to_world(placed[n].geom.com) for n in names}
    meshed = {n: placed[n].geom.features.mesh is not None for n in names}
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            if meshed[a] and meshed[b]:  # bounding spheres apart: they cannot touch
                reach = placed[a].geom.radius + placed[b].geom.radius + REACH_SLACK
                if float(np.linalg.norm(centre[a] - centre[b])) > reach:
                    continue
            ra, rb = Relation(), Relation()
            for x, y, rel in ((a, b, ra), (b, a, rb)):
                for m in plane_mates(placed[x], [placed[y]]):
                    if m.kind != "plane" or m.normal is None:
                        continue
                    rel.contact = True
                    rel.area += m.overlap
                    rel.normals.append(np.asarray(m.normal, float))
                    if m.normal @ up >= SUPPORT_COS:
                        rel.support = True
            for m in axis_mates(placed[a], [placed[b]], max_clearance):
                fa = next(f for f in placed[a].geom.axes if f.id == m.feature)
                fb = next(f for f in placed[b].geom.axes if f.id == m.target_feature)
                if fa.role == "hole" and fb.role == "hole":
                    ra.lined = rb.lined = True
                else:
                    ra.fit = rb.fit = True
                    ra.hosts |= fa.role == "hole"
                    rb.hosts |= fb.role == "hole"
            if ra.any:
                out[a][b] = ra
                out[b][a] = rb
    return out


def _clamped(rels: list[Relation]) -> bool:
    normals = [n for r in rels for n in r.normals]
    return any(float(n1 @ n2) < -_COS_OPPOSITE for i, n1 in enumerate(normals) for n2 in normals[i + 1 :])


def infer_sequence(placed: dict[str, Placed], base: str, up: np.ndarray, max_clearance: float = 2e-3) -> Sequence_:
    """The sequence (part, targets) grown from `base` over the parts' designed placements.

    Raises NoPathToBase with a sentence naming the first part that cannot be placed and why."""
    names = list(placed)
    order = {n: i for i, n in enumerate(names)}
    rel = relations(placed, up, max_clearance)
    height = {n: float(placed[n].to_world(placed[n].geom.com) @ up) for n in names}
    done = {base}
    seq: Sequence_ = []
    while len(done) < len(names):
        best: tuple[tuple[float, ...], str] | None = None
        for c in names:
            if c in done:
                continue
            mine = {t: r for t, r in rel[c].items() if t in done}
            if not mine or any(r.support and t not in done for t, r in rel[c].items()):
                continue
            fit = any(r.fit for r in mine.values())
            support = any(r.support for r in mine.values())
            clamp = _clamped(list(mine.values()))
            if not (fit or support or clamp):
                continue
            kinds = 2 * (support or clamp) + fit
            waits = any(r.hosts and t not in done for t, r in rel[c].items())
            share = len(mine) / len(rel[c])
            key = (-kinds, waits, -share, height[c], order[c])
            if best is None or key < best[0]:
                best = (key, c)
        if best is None:
            raise NoPathToBase(_why_stuck(names, done, rel, base))
        c = best[1]
        mine = {t: r for t, r in rel[c].items() if t in done}
        targets = sorted(mine, key=lambda t: (mine[t].rank(), -mine[t].area, order[t]))
        seq.append((c, tuple(targets)))
        done.add(c)
    return seq


def _describe(r: Relation) -> str:
    if r.fit:
        return "a fit"
    if r.support:
        return "rests on it"
    if r.contact:
        return "a face contact that does not hold it (from above or the side)"
    return "holes lined up, nothing fitted in them"


def _why_stuck(names: list[str], done: set[str], rel: dict[str, dict[str, Relation]], base: str) -> str:
    """The sentence for the first part (in file order) that cannot be placed."""
    left = [n for n in names if n not in done]
    for c in left:
        if not rel[c]:
            return (
                f"'{c}' touches no other part at its designed placement (no face contact, no peg or hole "
                "fitted); give the sequence explicitly."
            )
    for c in left:
        waiting = [t for t, r in rel[c].items() if r.support and t not in done]
        mine = {t: r for t, r in rel[c].items() if t in done}
        if mine and not waiting:
            how = "; ".join(f"'{t}': {_describe(r)}" for t, r in mine.items())
            return (
                f"'{c}' is not held by what leads to the base '{base}' at its designed placement ({how}): "
                "no upward face under it, no peg or hole fitted to it, no opposite faces clamping it; "
                "give the sequence explicitly."
            )
    c = left[0]
    return (
        f"'{c}' touches nothing that leads to the base '{base}' at its designed placement "
        f"(it touches only {', '.join(repr(t) for t in rel[c])}, none of them held); give the sequence explicitly."
    )
