"""A free spin pushed off a collision (`checks._check_pose`): each angle the push tries is the pose
turned by exactly that angle about the hypothesis's spin line, on Cranfield draws where a spin is pushed
both onto angles that collide and onto angles that clear."""

from __future__ import annotations

from cadloc.alignment import checks
from cadloc.alignment.experiment import cranfield_assembly_doc, draw_observations
from cadloc.alignment.feasibility import world_box
from cadloc.alignment.frames import spin
from cadloc.alignment.mates import Placed
from cadloc.alignment.noise import noise_model
from cadloc.alignment.options import CorrectionOptions
from cadloc.alignment.plan import compile_plan, correct_planned
from cadloc.alignment.types import floats
from cadloc.cad.cranfield import cranfield_layout


def test_each_pushed_angle_is_tested_at_the_pose_turned_by_it(cranfield_features, monkeypatch):
    instances, sequence = cranfield_layout()
    asm = cranfield_assembly_doc(instances, sequence)
    plan = compile_plan(asm, cranfield_features, CorrectionOptions(noise=noise_model("table1")))
    spun = checks._collides_spun
    verdicts: list[bool] = []

    def compared(run, part, h, angle, onto, targets, turns, options) -> bool:
        got = spun(run, part, h, angle, onto, targets, turns, options)
        r, p = spin(h.rotation, h.position, *h.spin_line, angle)
        moved = Placed(part.name, part.geom, r[0], floats(p[0]))
        box = world_box(moved, run.plan.shape(part.name))
        want = bool(checks.collision(run, moved, box, h, onto, targets, turns, options))
        assert got == want, angle
        verdicts.append(got)
        return got

    monkeypatch.setattr(checks, "_collides_spun", compared)
    for obs in draw_observations(instances, asm.base, "table1", 7, 60)[:4]:
        correct_planned(plan, obs)
    assert True in verdicts and False in verdicts
