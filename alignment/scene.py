"""The parts placed so far in one correction, and the groups of parts that spin together.

A part whose spin stays free (a shaft in a round hole) starts a spin group about its free line. A later
part joins the group when it grips the group by a polygon (a pendulum's square hole on the shaft's
square) or sits on a feature of it off the line (a weight on the pendulum's pin); its observation then
turns the whole group. `Run` is one correction's scene with its placed parts' world bounding boxes and
spheres kept as arrays (what the collision and insertion-path tests ask first). World frame, metres,
radians.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterable, Mapping
from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial.transform import Rotation

from cadloc.cad.model import Pose

from . import quat
from .feasibility import FEW_ROWS, BoundLists, world_box
from .frames import spin, twist_angle
from .hypotheses import Hypothesis, turned
from .mates import Mate, Placed
from .model import Observation, PartCorrection
from .results import relative, residual
from .types import FloatArray, floats

if TYPE_CHECKING:
    from .plan import AssemblyPlan

TargetsOf = Callable[[str], tuple[str, ...]]


class Scene:
    """The placed parts (world poses and free spin lines), their corrections, and the spin groups."""

    def __init__(self, observations: Mapping[str, Observation]) -> None:
        self.placed: dict[str, Placed] = {}
        self.out: dict[str, PartCorrection] = {}
        self.groups: dict[str, list[str]] = {}
        self.obs: dict[str, Observation] = dict(observations)
        self.on_move: Callable[[str], None] | None = None  # told when a placed part turns
        self.children: dict[str, list[str]] = {}  # the parts placed with each part as first target
        # the parts `view` turned, by name and angle (with the sign of a zero): the pose turned, and the turned
        self._turned: dict[tuple[str, float, float], tuple[Placed, Placed]] = {}

    def view(self, names: Iterable[str], turns: Mapping[str, float]) -> list[Placed]:
        """The named parts, with every member of a turned part's group turned by the same angle."""
        if not turns:
            placed = self.placed
            return [placed[n] for n in names]
        angle = {}
        for t, a in turns.items():
            for m in self.groups.get(t, [t]):
                angle[m] = a
        return [self._turn(n, angle[n]) if n in angle else self.placed[n] for n in names]

    def _turn(self, name: str, angle: float) -> Placed:
        """`turned(self.placed[name], angle)`, made once per pose and angle (many hypotheses share a turn)."""
        base = self.placed[name]
        key = (name, angle, math.copysign(1.0, angle))
        found = self._turned.get(key)
        if found is not None and found[0] is base:
            return found[1]
        t = turned(base, angle)
        self._turned[key] = (base, t)
        return t

    def turn_group(self, name: str, angle: float, targets_of: TargetsOf) -> None:
        """Turn `name`'s spin group by `angle` (rad) about its line, updating poses and corrections."""
        for m in self.groups.get(name, [name]):
            t = turned(self.placed[m], angle)
            self.placed[m] = t
            if self.on_move is not None:
                self.on_move(m)
            old = self.out[m]
            pose = Pose(t.position, t.rotation.as_quat())
            spin_axis = old.spin_axis
            if spin_axis is not None:
                assert t.spin_axis is not None
                r, p = spin(Rotation.identity(), spin_axis[0], *t.spin_axis, angle)
                spin_axis = (floats(p[0]), floats(r[0].apply(spin_axis[1])))
            self.out[m] = dataclasses.replace(
                old, pose=pose, residual=residual(self.obs.get(m), pose), spin_axis=spin_axis
            )
        members = self.groups.get(name, [name])
        moved = dict.fromkeys([*members, *(c for m in members for c in self.children.get(m, ()))])
        for m in moved:  # relative poses of the turned parts and of everything placed on them
            pc = self.out.get(m)
            tg = targets_of(m)
            if pc is not None and tg and pc.pose is not None and tg[0] in self.placed:
                self.out[m] = dataclasses.replace(pc, relative_pose=relative(self.placed[tg[0]], pc.pose))

    def record(self, name: str, pc: PartCorrection, targets_of: TargetsOf) -> None:
        """Keep a part's correction (and which part it hangs from, for `turn_group`)."""
        self.out[name] = pc
        tg = targets_of(name)
        if tg:
            self.children.setdefault(tg[0], []).append(name)

    def join(self, name: str, group_of: str) -> None:
        g = self.groups.setdefault(group_of, [group_of])
        if name not in g:
            g.append(name)
        self.groups[name] = g
        line = self.placed[group_of].spin_axis
        p = self.placed[name]
        self.placed[name] = Placed(p.name, p.geom, p.rotation, p.position, line)

    def commit_spins(self, inst: str, h: Hypothesis, pc: PartCorrection, targets_of: TargetsOf) -> None:
        """Apply what the chosen hypothesis says about free spins: turn the group it sat on, turn a group
        it grips by a polygon, join that group, or start a group of its own about its free spin line.
        `pc`'s relative pose is on its first target as placed when this is called (`results.part_result`
        on the first of the targets the hypothesis was tested on): made again only if that target turned."""
        if h.turn is not None:
            target, angle = h.turn
            self.turn_group(target, angle, targets_of)
            self.join(inst, target)
            return
        first = next(t for t in targets_of(inst) if t in self.placed)
        was = self.placed[first]
        gripped = turn_coupled(self.placed[inst], h.mates, self.placed)
        for name, t in gripped.items():
            line = self.placed[name].spin_axis
            assert line is not None
            angle = twist_angle(t.rotation * self.placed[name].rotation.inv(), line[1])
            self.turn_group(name, angle, targets_of)
            self.join(inst, name)
        if not gripped and pc.spin_axis is not None:
            p = self.placed[inst]
            self.placed[inst] = Placed(inst, p.geom, p.rotation, p.position, pc.spin_axis)
            self.groups[inst] = [inst]
        if self.placed[first] is was:  # the same target pose, the same relative pose
            return
        old = self.out[inst]
        assert old.pose is not None
        self.out[inst] = dataclasses.replace(old, relative_pose=relative(self.placed[first], old.pose))


class Run:
    """One correction: the scene, and the placed parts' world bounding boxes and spheres as arrays."""

    def __init__(self, plan: AssemblyPlan, observations: Mapping[str, Observation]) -> None:
        self.plan = plan
        self.scene = Scene(observations)
        self.scene.on_move = self.moved
        # the placed parts' bounding spheres, one row each in placement order (the order of scene.placed)
        self.names: list[str] = []
        self.rows: dict[str, int] = {}
        self._centres = np.zeros((max(len(plan.order), 1), 3))
        self._radii = np.zeros(max(len(plan.order), 1))
        self._lo = np.zeros((3, len(self._radii)))  # and their world bounding boxes (`world_box`), by columns
        self._hi = np.zeros_like(self._lo)
        self.pending: dict[int, tuple[Placed, list[Placed], dict[str, float]]] = {}  # for `checks.reason`, by id(h)
        self._bounds: tuple[FloatArray, FloatArray, FloatArray, FloatArray] | None = None  # until a part moves
        self._lists: BoundLists | None = None  # the same, as plain floats (until a part moves)

    def put(self, name: str, placed: Placed) -> None:
        self.scene.placed[name] = placed
        self.moved(name)

    def moved(self, name: str) -> None:
        self._bounds = self._lists = None
        placed = self.scene.placed[name]
        box = world_box(placed, self.plan.shape(name))
        row = self.rows.get(name)
        if row is None:
            row = self.rows[name] = len(self.names)
            self.names.append(name)
            if row >= len(self._radii):
                self._centres, self._radii = (
                    np.concatenate([a, np.zeros_like(a)]) for a in (self._centres, self._radii)
                )
                self._lo, self._hi = (np.concatenate([a, np.zeros_like(a)], axis=1) for a in (self._lo, self._hi))
        self._centres[row] = placed.world_com
        self._radii[row] = placed.geom.radius
        self._lo[:, row], self._hi[:, row] = box

    def spheres(self) -> tuple[FloatArray, FloatArray]:
        """The placed parts' bounding spheres, in the order of `names`: world centres (n, 3) and radii
        (n,), m (views: valid until the next part is placed or moved)."""
        n = len(self.names)
        return self._centres[:n], self._radii[:n]

    def bounds(self) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """The placed parts' world bounding boxes and spheres, in the order of `names`: box corners lo, hi
        as (3, n) coordinate rows, sphere centres (n, 3) and radii (n,), m (views: valid until the next
        part is placed or moved)."""
        if self._bounds is None:
            n = len(self.names)
            self._bounds = self._lo[:, :n], self._hi[:, :n], self._centres[:n], self._radii[:n]
        return self._bounds

    def bound_lists(self) -> BoundLists | None:
        """`bounds` as plain floats (`tolist` of each array, made once until the next part is placed or
        moved): what the loops of `feasibility.near_rows` and `sweep_spans` read, up to FEW_ROWS placed
        parts; None above (they read the arrays then, and a list of every placed part made at every move
        would cost in proportion to the assembly at each part)."""
        if len(self.names) > FEW_ROWS:
            return None
        if self._lists is None:
            lo, hi, centres, radii = self.bounds()
            self._lists = (lo.tolist(), hi.tolist(), centres.tolist(), radii.tolist())
        return self._lists


def turn_coupled(part: Placed, mates: list[Mate], placed: Mapping[str, Placed]) -> dict[str, Placed]:
    """Targets whose spin is free and which the part grips by a polygon mate, turned (about their free
    axis, by the smallest angle) so that the polygon sections line up with the part's."""
    out: dict[str, Placed] = {}
    for m in mates:
        if m.kind != "polygon":
            continue
        t = placed.get(m.target)
        if t is None or t.spin_axis is None or m.target in out:
            continue
        f = next(a for a in part.geom.axes if a.id == m.feature)
        g = next(a for a in t.geom.axes if a.id == m.target_feature)
        q, u = t.spin_axis
        fx, gx = part.rotation.apply(f.x_dir), t.rotation.apply(g.x_dir)
        ang = float(np.arctan2(u @ quat.cross(gx, fx), gx @ fx))  # numpy.cross's products and differences
        step = 2 * np.pi / max(g.sides, 1) if abs(g.width - g.height) < 1e-9 else np.pi
        ang = (ang + step / 2) % step - step / 2
        out[m.target] = turned(t, ang)
    return out
