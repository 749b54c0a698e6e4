"""How far a corrected pose is from the truth, as the contract judges it: relative to the part's
target, modulo the part's symmetry, and outside its free degrees of freedom (a free spin is turned
to the truth before measuring). Positions are those of the part's frame origin (of the symmetric twin
that fits best), in m; angles are geodesic (rad); roll, pitch, yaw are the xyz Euler angles of the
remaining rotation error."""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from cadloc.cad.model import Pose

from .frames import spin, twist_angle
from .parts import PartGeometry
from .types import FloatArray, Line, floats


@dataclass(frozen=True)
class PoseError:
    position: float
    angle: float
    rpy: FloatArray


def pose_error(est: Pose, true: Pose, geom: PartGeometry, spin_axes: Sequence[Line] = ()) -> PoseError:
    """Error of `est` against `true` (both in one frame); `spin_axes` (point, direction) in that frame
    are free spins of the estimate, turned in order to the truth. The part's continuous symmetry axis
    is always free."""
    rt, pt = true.rotation, true.position
    c = geom.sym_center
    best: PoseError | None = None
    for i in range(len(geom.sym_rotations)):
        r = est.rotation * geom.sym_rotations[i]
        p = est.position + est.rotation.apply(c) - r.apply(c)
        lines: list[Line | None] = list(spin_axes)
        if geom.sym_axis is not None:
            lines.append(None)
        for line in lines:
            q, u = line if line is not None else (r.apply(c) + p, r.apply(geom.sym_axis))
            rr, pp = spin(r, p, q, u, twist_angle(rt * r.inv(), u))
            r, p = rr[0], pp[0]
        err = r * rt.inv()
        ang = float(err.magnitude())
        pos = float(np.linalg.norm(p - pt))
        if best is None or pos / 1e-3 + ang / 1e-2 < best.position / 1e-3 + best.angle / 1e-2:
            with warnings.catch_warnings():  # gimbal lock in a near-zero error is harmless here
                warnings.simplefilter("ignore", UserWarning)
                best = PoseError(pos, ang, floats(err.as_euler("xyz")))
    assert best is not None
    return best
