"""The feasibility checks' cheaper forms give what their plain forms give, bit for bit, on Cranfield draws:
each fast form is run next to the plain one (the code as it was) on every call a correction makes, and the
verdicts, mates, poses and reports are compared exactly."""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest

from cadloc.alignment import checks, feasibility, scene
from cadloc.alignment.experiment import cranfield_assembly_doc, draw_observations
from cadloc.alignment.feasibility import (
    _angle_in_plane,
    _plane_basis,
    _spin_basis,
    near_rows,
    path_blocked,
    sweep_clear,
    world_box,
)
from cadloc.alignment.hypotheses import turned
from cadloc.alignment.mates import FLUSH_GAP, MIN_OVERLAP_SAMPLES, OVERLAP_CHUNK, Mate, Placed
from cadloc.alignment.noise import noise_model
from cadloc.alignment.options import CorrectionOptions
from cadloc.alignment.plan import compile_plan, correct_planned
from cadloc.alignment.results import relative
from cadloc.alignment.types import floats
from cadloc.cad.cranfield import cranfield_layout

DRAWS = 4


@pytest.fixture(scope="module")
def cranfield(cranfield_features):
    instances, sequence = cranfield_layout()
    asm = cranfield_assembly_doc(instances, sequence)
    plan = compile_plan(asm, cranfield_features, CorrectionOptions(noise=noise_model("table1")))
    return plan, draw_observations(instances, asm.base, "table1", 7, 60)[:DRAWS]


def _run(cranfield) -> list[dict]:
    plan, draws = cranfield
    return [{n: pc.to_dict() for n, pc in correct_planned(plan, obs).parts.items()} for obs in draws]


# ------------------------------------------------------------------------------------ plain forms


def _plain_contact_overlap(part, a, target, b, least=False):
    pa, pb = part.geom.areas[a], target.geom.areas[b]
    if pa <= pb:
        src, i, dst, j = part, a, target, b
    else:
        src, i, dst, j = target, b, part, a
    reg_s, reg_d = src.geom.regions[i], dst.geom.regions[j]
    if not len(reg_s.samples):
        return 0.0
    local = dst.to_local(src.to_world(reg_s.samples))
    xy = (local - dst.geom.points[j]) @ reg_d.basis.T
    if least:
        hits, start, step = 0, 0, OVERLAP_CHUNK
        while start < len(xy) and hits < MIN_OVERLAP_SAMPLES:
            hits += int(reg_d.contains(xy[start : start + step]).sum())
            start, step = start + step, step * 4
    else:
        hits = int(reg_d.contains(xy).sum())
    if hits < MIN_OVERLAP_SAMPLES:
        return 0.0
    return float(min(pa, pb) * hits / len(reg_s.samples))


def _plain_region_gap(part, a, target, b):
    sa = part.geom.regions[a].samples
    sb = target.geom.regions[b].samples
    if not len(sa) or not len(sb):
        return np.inf
    wa, wb = part.to_world(sa), target.to_world(sb)
    gap = np.maximum(0.0, np.maximum(wb.min(0) - wa.max(0), wa.min(0) - wb.max(0)))
    return float(np.linalg.norm(gap))


def _plain_plane_mates(part, targets, least=False, flush=True):
    from cadloc.alignment.mates import _COS_ANGLE_TOL, PLANE_TOL

    g = part.geom
    if not len(g.normals):
        return []
    fresh = Placed(part.name, g, part.rotation, part.position, part.spin_axis)  # nothing cached
    n, off = fresh.world_normals, fresh.world_offsets
    out = []
    for t0 in targets:
        t = Placed(t0.name, t0.geom, t0.rotation, t0.position, t0.spin_axis)
        tg = t.geom
        if not len(tg.normals):
            continue
        m, toff = t.world_normals, t.world_offsets
        dot = n @ m.T
        contact = (dot < -_COS_ANGLE_TOL) & (np.abs(off[:, None] + toff[None]) < PLANE_TOL)
        pairs = (dot > _COS_ANGLE_TOL) & (np.abs(off[:, None] - toff[None]) < PLANE_TOL)
        for a, b in zip(*np.nonzero(contact), strict=True):
            ov = _plain_contact_overlap(fresh, a, t, b, least)
            if ov > 0:
                out.append(Mate("plane", g.plane_ids[a], t.name, tg.plane_ids[b], overlap=ov, normal=m[b]))
        if not flush:
            continue
        for a, b in zip(*np.nonzero(pairs), strict=True):
            if _plain_region_gap(fresh, a, t, b) <= FLUSH_GAP:
                out.append(Mate("flush", g.plane_ids[a], t.name, tg.plane_ids[b], normal=m[b]))
    return out


def _mate_bits(m: Mate) -> tuple:
    normal = None if m.normal is None else floats(m.normal).tobytes()
    line = None if m.line is None else (floats(m.line[0]).tobytes(), floats(m.line[1]).tobytes())
    return (m.kind, m.feature, m.target, m.target_feature, line, m.clearance, m.overlap, normal)


def _placed_bits(p: Placed) -> tuple:
    return (p.name, floats(p.rotation.as_quat()).tobytes(), floats(p.position).tobytes())


# ------------------------------------------------------------------------------------------ tests


def test_plane_mates_are_those_of_the_plain_form(cranfield, monkeypatch):
    fast = checks.plane_mates
    calls = []

    def compared(part, targets, least=False, flush=True):
        got = fast(part, targets, least, flush)
        want = _plain_plane_mates(part, targets, least, flush)
        assert [_mate_bits(m) for m in got] == [_mate_bits(m) for m in want]
        calls.append(len(got))
        return got

    monkeypatch.setattr(checks, "plane_mates", compared)
    _run(cranfield)
    assert calls and any(calls)


def test_world_regions_are_the_samples_moved(cranfield_features):
    from cadloc.alignment.parts import PartGeometry

    rng = np.random.default_rng(3)
    for f in cranfield_features.values():
        g = PartGeometry(f)
        q = rng.normal(size=4)
        from scipy.spatial.transform import Rotation

        p = Placed("x", g, Rotation.from_quat(q / np.linalg.norm(q)), rng.normal(0, 0.1, 3))
        for i in range(len(g.regions)):
            w, lo, hi = p.world_region(i)
            want = p.to_world(g.regions[i].samples)
            assert w.tobytes() == want.tobytes()
            if len(want):
                assert lo.tobytes() == want.min(0).tobytes() and hi.tobytes() == want.max(0).tobytes()
            assert p.world_region(i) is p.world_region(i) or p.world_region(i)[0] is w
        assert p.quat_list == p.quat.tolist() and p.position_list == p.position.tolist()


def test_the_near_rows_and_sweeps_over_the_bound_lists_are_those_over_arrays(cranfield, monkeypatch):
    fast_near, fast_sweep = checks.near_list, checks.sweep_clear
    seen = {"near": 0, "sweep": 0}

    def near(box, sphere, boxes, spheres, lists=None):
        got = fast_near(box, sphere, boxes, spheres, lists)
        assert lists is not None and lists == tuple(a.tolist() for a in (*boxes, *spheres))
        assert got == near_rows(box, sphere, boxes, spheres).tolist()
        seen["near"] += 1
        return got

    def sweep(part, box, axes, rows_of, boxes, spheres, lists=None):
        got = fast_sweep(part, box, axes, rows_of, boxes, spheres, lists)
        assert got == sweep_clear(part, box, axes, rows_of, boxes, spheres)
        seen["sweep"] += 1
        return got

    monkeypatch.setattr(checks, "near_list", near)
    monkeypatch.setattr(checks, "sweep_clear", sweep)
    _run(cranfield)
    assert seen["near"] and seen["sweep"]


def _plain_path(run, h, part, box, onto, targets, turns, penetration):
    """`checks.path` as it was: no sweep test when a spin group is turned."""
    axes = feasibility.insertion_axes(part, h.mates, targets)
    if not axes:
        return ""
    lo, hi, centres, radii = run.bounds()
    if not turns and sweep_clear(part, box, axes, run.rows, (lo, hi), (centres, radii)):
        return ""
    rows = set(np.flatnonzero(feasibility.path_reach(part, h.mates, targets, centres, radii, h.spin_line, axes)))
    for t in turns:
        rows.update(run.rows[m] for m in run.scene.groups.get(t, [t]) if m in run.rows)
    exclude = {*onto, part.name}
    names = [run.names[r] for r in sorted(rows) if run.names[r] not in exclude]
    plan = run.plan

    def penetrates(a, b):
        return checks.COLLISIONS.penetrates(a, plan.shape(a.name), b, plan.shape(b.name), penetration)

    return path_blocked(part, h.mates, targets, run.scene.view(names, turns), penetrates, h.spin_line, axes)


def test_a_turned_groups_sweep_gives_the_paths_verdict(cranfield, monkeypatch):
    fast = checks.path
    turned_calls = []

    def compared(run, h, part, box, onto, targets, turns, penetration):
        got = fast(run, h, part, box, onto, targets, turns, penetration)
        assert got == _plain_path(run, h, part, box, onto, targets, turns, penetration)
        if turns:
            turned_calls.append(got)
            lo, hi, centres, radii = checks.turned_bounds(run, turns)
            moved = {n for t in turns for n in run.scene.groups.get(t, [t])}
            for name, row in run.rows.items():  # each row as `Run.moved` keeps it, turned or not
                o = run.scene.view([name], turns)[0] if name in moved else run.scene.placed[name]
                (l0, l1, l2), (h0, h1, h2) = world_box(o, run.plan.shape(name))
                assert lo[:, row].tolist() == [l0, l1, l2] and hi[:, row].tolist() == [h0, h1, h2]
                assert centres[row].tobytes() == floats(o.world_com).tobytes()
                assert radii[row] == o.geom.radius
        return got

    monkeypatch.setattr(checks, "path", compared)
    _run(cranfield)
    assert turned_calls


def test_mates_made_only_when_a_test_needs_them_give_the_same_verdicts_and_mates(cranfield, monkeypatch):
    fast = checks.check
    lazy: list[bool] = []
    flushed: list[int] = []

    def compared(run, h, geom, inst, onto, turns, options, known=None, remember=None, structure=False, **kw):
        mates = kw.get("mates")
        if mates is None:  # the flush pairs of a feasible hypothesis are those `plane_mates` finds at its pose
            axis, pose = h.mates, Placed(inst, geom, h.rotation, floats(h.position))
            fast(run, h, geom, inst, onto, turns, options, known, remember, structure, **kw)
            if h.feasible and not structure and not any(m.line is None for m in axis):
                want = _plain_plane_mates(pose, run.scene.view(onto, turns), least=True) + axis
                assert [_mate_bits(m) for m in h.mates] == [_mate_bits(m) for m in want]
                flushed.append(sum(m.kind == "flush" for m in h.mates))
            return None
        eager = copy.copy(h)
        eager.mates = mates()
        memo = (dict(remember[0]), remember[1]) if remember is not None else None
        fast(
            run,
            eager,
            geom,
            inst,
            onto,
            turns,
            options,
            known,
            memo,
            structure,
            verdict_only=kw.get("verdict_only", False),
        )
        fast(run, h, geom, inst, onto, turns, options, known, remember, structure, **kw)
        for a, b in ((h, eager),):
            assert (a.feasible, a.why, a.why_part, a.spin_pushed) == (b.feasible, b.why, b.why_part, b.spin_pushed)
            assert floats(a.rotation.as_quat()).tobytes() == floats(b.rotation.as_quat()).tobytes()
            assert floats(a.position).tobytes() == floats(b.position).tobytes()
        if h.feasible:
            assert [_mate_bits(m) for m in h.mates] == [_mate_bits(m) for m in eager.mates]
        lazy.append(bool(h.mates))
        return None

    collide = checks.collision

    def seen_with_mates(run, part, box, h, onto, targets, turns, options, record=False, known=None, remember=None):
        if any(t.name not in (known or {}) for t in targets):  # a target left to test may be gripped
            assert h.mates
        return collide(run, part, box, h, onto, targets, turns, options, record, known, remember)

    monkeypatch.setattr(checks, "collision", seen_with_mates)
    monkeypatch.setattr(checks, "check", compared)
    from cadloc.alignment import correction

    monkeypatch.setattr(correction, "check", compared)
    _run(cranfield)
    assert True in lazy and False in lazy  # some made their mates, some were decided without
    assert any(flushed)


def _plain_commit_spins(self, inst, h, pc, targets_of):
    """`Scene.commit_spins` as it was: the relative pose made again in every case."""
    if h.turn is not None:
        target, angle = h.turn
        self.turn_group(target, angle, targets_of)
        self.join(inst, target)
        return
    gripped = _plain_turn_coupled(self.placed[inst], h.mates, self.placed)
    for name, t in gripped.items():
        line = self.placed[name].spin_axis
        angle = scene.twist_angle(t.rotation * self.placed[name].rotation.inv(), line[1])
        self.turn_group(name, angle, targets_of)
        self.join(inst, name)
    if not gripped and pc.spin_axis is not None:
        p = self.placed[inst]
        self.placed[inst] = Placed(inst, p.geom, p.rotation, p.position, pc.spin_axis)
        self.groups[inst] = [inst]
    first = next(t for t in targets_of(inst) if t in self.placed)
    old = self.out[inst]
    self.out[inst] = dataclasses.replace(old, relative_pose=relative(self.placed[first], old.pose))


def _plain_turn_coupled(part, mates, placed):
    """`scene.turn_coupled` as it was, with numpy.cross."""
    out = {}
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
        ang = float(np.arctan2(u @ np.cross(gx, fx), gx @ fx))
        step = 2 * np.pi / max(g.sides, 1) if abs(g.width - g.height) < 1e-9 else np.pi
        ang = (ang + step / 2) % step - step / 2
        out[m.target] = turned(t, ang)
    return out


def test_turn_coupled_and_commit_spins_are_their_plain_forms(cranfield, monkeypatch):
    fast = scene.turn_coupled
    gripped = []

    def compared(part, mates, placed):
        got = fast(part, mates, placed)
        want = _plain_turn_coupled(part, mates, placed)
        assert {n: _placed_bits(p) for n, p in got.items()} == {n: _placed_bits(p) for n, p in want.items()}
        gripped.append(len(got))
        return got

    monkeypatch.setattr(checks, "turn_coupled", compared)
    monkeypatch.setattr(scene, "turn_coupled", compared)
    got = _run(cranfield)
    assert any(gripped)
    monkeypatch.setattr(scene.Scene, "commit_spins", _plain_commit_spins)
    assert _run(cranfield) == got


def test_the_angle_in_a_spin_axiss_plane_is_the_same_with_its_basis_made_once():
    rng = np.random.default_rng(5)
    for _ in range(2000):
        u = rng.normal(size=3)
        if rng.random() < 0.3:
            u[rng.integers(3)] = 0.0
        u /= np.linalg.norm(u)
        ut = tuple(u.tolist())
        v = tuple(rng.normal(size=3).tolist())
        assert _spin_basis(ut) == _plane_basis(ut)
        assert _angle_in_plane(v, ut, _spin_basis(ut)) == _angle_in_plane(v, ut)


def test_a_turned_view_is_the_part_turned_and_follows_its_pose(cranfield, monkeypatch):
    fast = scene.Scene.view
    views = []

    def compared(self, names, turns):
        names = list(names)
        got = fast(self, names, turns)
        angle = {m: a for t, a in turns.items() for m in self.groups.get(t, [t])}
        want = [turned(self.placed[n], angle[n]) if n in angle else self.placed[n] for n in names]
        assert [_placed_bits(p) for p in got] == [_placed_bits(p) for p in want]
        assert all(g.spin_axis is w.spin_axis for g, w in zip(got, want, strict=True))
        views.append(bool(turns))
        return got

    monkeypatch.setattr(scene.Scene, "view", compared)
    _run(cranfield)
    assert True in views
    s = scene.Scene({})  # a pose moved after it was viewed turned: the new pose is turned
    plan, _ = cranfield
    g = plan.geometry(plan.order[1])
    line = (np.zeros(3), np.array([0.0, 0.0, 1.0]))
    from scipy.spatial.transform import Rotation

    s.placed["a"] = Placed("a", g, Rotation.identity(), np.zeros(3), line)
    first = s.view(["a"], {"a": 0.3})[0]
    assert s.view(["a"], {"a": 0.3})[0] is first
    s.placed["a"] = Placed("a", g, Rotation.identity(), np.array([0.0, 0.0, 1.0]), line)
    moved = s.view(["a"], {"a": 0.3})[0]
    assert _placed_bits(moved) == _placed_bits(turned(s.placed["a"], 0.3)) != _placed_bits(first)
    assert _placed_bits(s.view(["a"], {"a": -0.0})[0]) == _placed_bits(turned(s.placed["a"], -0.0))


def test_a_placed_parts_cached_values_are_made_once_and_kept(cranfield_features):
    from scipy.spatial.transform import Rotation

    from cadloc.alignment.parts import PartGeometry

    g = PartGeometry(next(iter(cranfield_features.values())))
    p = Placed("x", g, Rotation.from_rotvec([0.1, 0.2, 0.3]), np.array([0.01, 0.02, 0.03]))
    assert "matrix" not in p.__dict__
    m = p.matrix
    assert p.__dict__["matrix"] is m and p.matrix is m
    assert m.tobytes() == floats(p.rotation.as_matrix()).tobytes()
    assert p.world_com.tobytes() == (np.asarray(g.com) @ m.T + p.position).tobytes()
    assert type(p).matrix.__doc__ and type(p).matrix.name == "matrix"


def test_a_relative_pose_is_the_plain_forms(cranfield_features):
    from scipy.spatial.transform import Rotation

    from cadloc.alignment import quat
    from cadloc.alignment.parts import PartGeometry
    from cadloc.cad.model import Pose

    g = PartGeometry(next(iter(cranfield_features.values())))
    rng = np.random.default_rng(8)
    for _ in range(200):
        t = Placed("t", g, Rotation.from_quat(rng.normal(size=4)), rng.normal(0, 0.1, 3))
        q = rng.normal(size=4)
        pose = Pose(rng.normal(0, 0.1, 3), q / np.linalg.norm(q))
        qi = quat.conj(floats(t.rotation.as_quat()))
        pi = -quat.rotate(qi, floats(t.position))
        want = Pose(pi + quat.rotate(qi, floats(pose.position)), quat.mul(qi, floats(pose.orientation)))
        got = relative(t, pose)
        assert got.position.tobytes() == want.position.tobytes()
        assert got.orientation.tobytes() == want.orientation.tobytes()


def test_cheap_first_is_the_stable_sort_by_cost(cranfield):
    plan, _ = cranfield
    names = [n for n in plan.order if n in plan.assembly.parts]
    rng = np.random.default_rng(9)
    from scipy.spatial.transform import Rotation

    line = (np.zeros(3), np.array([0.0, 0.0, 1.0]))
    for _ in range(50):
        objs = [
            Placed(n, plan.geometry(n), Rotation.identity(), np.zeros(3), line if rng.random() < 0.5 else None)
            for n in rng.permutation(names)[: rng.integers(0, len(names) + 1)]
        ]
        want = sorted(objs, key=lambda o: o.spin_axis is not None and plan.shape(o.name).axis is None)
        assert [id(o) for o in checks._cheap_first(objs, plan)] == [id(o) for o in want]


def test_the_hint_moves_the_part_hit_last_to_the_front_and_keeps_every_part(cranfield, monkeypatch):
    plan, _ = cranfield
    names = [n for n in plan.order if n in plan.assembly.parts]
    from scipy.spatial.transform import Rotation

    monkeypatch.setattr(checks, "LAST_HIT", {})
    objs = [Placed(n, plan.geometry(n), Rotation.identity(), np.zeros(3)) for n in names]
    key = ("part", 3)
    assert checks._hinted(objs, key) is objs  # nothing hit yet: the order as given
    for k, o in enumerate(objs):
        checks._note_hit(key, o.name)
        got = checks._hinted(objs, key)
        assert [id(x) for x in got] == [id(o)] + [id(x) for j, x in enumerate(objs) if j != k]
    checks._note_hit(key, "a part not among them")
    assert checks._hinted(objs, key) is objs
    monkeypatch.setattr(checks, "LAST_HIT_LIMIT", 2)
    checks._note_hit(("a", 0), "x")
    checks._note_hit(("b", 0), "y")  # full: the hints are dropped, only this one is kept
    assert checks.LAST_HIT == {("b", 0): "y"}


def test_the_order_hints_change_no_answer(cranfield, monkeypatch):
    """The same corrections with no hints and with misleading ones (every hypothesis told it last hit some
    other part, targets and placed parts alike), each with an empty verdict cache so that every test runs in
    the order the hints give: the same reports, bit for bit."""
    plan, _ = cranfield
    monkeypatch.setattr(checks, "LAST_HIT", {})
    monkeypatch.setattr(checks, "COLLISIONS", feasibility.Collisions())
    plain = _run(cranfield)
    seen = dict(checks.LAST_HIT)
    assert seen  # the corrections hit parts, so the hints were used below
    names = [n for n in plan.order if n in plan.assembly.parts]
    wrong = {key: names[(names.index(hit) + 1 + len(key[0])) % len(names)] for key, hit in seen.items()}
    wrong |= {(n, i): names[(k + i) % len(names)] for k, n in enumerate(names) for i in range(-1, 40)}
    monkeypatch.setattr(checks, "LAST_HIT", wrong)
    monkeypatch.setattr(checks, "COLLISIONS", feasibility.Collisions())
    assert _run(cranfield) == plain


def test_a_hint_never_reports_a_placed_part_where_a_target_is_hit(cranfield, monkeypatch):
    """`collision` with every part of the scene as the hint, next to it with none, on each call a correction
    makes: the same answer, and the part reported is a target exactly when it is without hints (a spin is
    pushed off a placed part, never off a target)."""
    collide = checks.collision
    compared = []

    def with_every_hint(run, part, box, h, onto, targets, turns, options, record=False, known=None, remember=None):
        saved = checks.LAST_HIT
        try:
            checks.LAST_HIT = {}
            h0 = copy.copy(h)
            want = collide(run, part, box, h0, onto, targets, turns, options, record, known, None)
            for name in run.scene.placed:
                checks.LAST_HIT = {(part.name, h.index): name}
                h1 = copy.copy(h)
                got = collide(run, part, box, h1, onto, targets, turns, options, record, known, None)
                assert got == want
                if record and want:
                    assert (h1.why_part in onto) == (h0.why_part in onto)
                compared.append(record and bool(want))
        finally:
            checks.LAST_HIT = saved
        return collide(run, part, box, h, onto, targets, turns, options, record, known, remember)

    monkeypatch.setattr(checks, "collision", with_every_hint)
    _run(cranfield)
    assert any(compared)  # some recorded collisions were compared under every hint


def test_a_hint_naming_a_placed_part_still_reports_the_target_hit(cranfield, monkeypatch):
    """The base lifted 10 mm off its pose penetrates a part mounted on it (its target here) and the base as
    placed: recorded, the target is reported whichever part the hint names."""
    collide = checks.collision
    captured = {}

    def capture(run, part, box, h, *args, **kwargs):
        captured["run"], captured["h"] = run, h
        return collide(run, part, box, h, *args, **kwargs)

    monkeypatch.setattr(checks, "collision", capture)
    _run(cranfield)
    run, plan = captured["run"], captured["run"].plan
    base = plan.assembly.base
    b = run.scene.placed[base]
    up = -floats(plan.assembly.gravity) / np.linalg.norm(plan.assembly.gravity)
    part = Placed(base, b.geom, b.rotation, floats(b.position + 0.01 * up))
    shape, pen = plan.shape(base), plan.options.penetration
    hit = [
        n
        for n, o in run.scene.placed.items()
        if n != base and checks.COLLISIONS.penetrates(part, shape, o, plan.shape(n), pen)
    ]
    assert hit and checks.COLLISIONS.penetrates(part, shape, b, shape, pen)
    onto = [hit[0]]
    targets = run.scene.view(onto, {})
    for name in run.scene.placed:
        monkeypatch.setattr(checks, "LAST_HIT", {(base, 5): name})
        h = dataclasses.replace(captured["h"], mates=[], index=5)
        got = collide(run, part, world_box(part, shape), h, onto, targets, {}, plan.options, True)
        assert got == checks.COLLIDES and h.why_part == onto[0], name
