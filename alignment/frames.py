"""Small rigid-motion helpers on scipy Rotations and numpy vectors (world frame, metres, radians)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from cadloc.cad.model import Pose

from . import quat
from .types import FloatArray, floats


def unit(v: FloatArray) -> FloatArray:
    w = np.asarray(v, float)
    return floats(w / np.linalg.norm(w, axis=-1, keepdims=True))


def rotation_between(a: np.ndarray, b: np.ndarray) -> Rotation:
    """The smallest rotation taking unit vector a onto unit vector b (a half turn if antiparallel)."""
    a, b = unit(a), unit(b)
    c = quat.cross(a, b)
    s, cos = np.linalg.norm(c), float(a @ b)
    if s < 1e-12:
        if cos > 0:
            return Rotation.identity()
        perp = np.cross(a, [1.0, 0, 0] if abs(a[0]) < 0.9 else [0, 1.0, 0])
        return Rotation.from_rotvec(unit(perp) * np.pi)
    return Rotation.from_rotvec(c / s * np.arctan2(s, cos))


def twist_angle(r: Rotation, axis: np.ndarray) -> float:
    """The angle of the twist of r about the unit axis (swing-twist decomposition), in (-pi, pi]."""
    q = r.as_quat()
    ang = 2 * np.arctan2(q[:3] @ axis, q[3])
    return float((ang + np.pi) % (2 * np.pi) - np.pi)


def spin(
    pose_r: Rotation, pose_p: FloatArray, point: FloatArray, axis: FloatArray, theta: FloatArray | float
) -> tuple[Rotation, FloatArray]:
    """Rotate the pose (R, p) about the world line (point, axis) by theta (scalar or (n,) array):
    (Rotation of length n, (n, 3) positions)."""
    if np.ndim(theta) == 0:  # one angle: the single-pose paths of `quat` (the same operations, fewer calls)
        s1 = quat.about(floats(axis), float(theta))
        q1 = quat.mul(s1, floats(pose_r.as_quat()))
        p1 = point + quat.rotate(s1, floats(pose_p) - point)
        return Rotation.from_quat(q1[None]), floats(p1[None])
    theta = np.atleast_1d(np.asarray(theta, dtype=np.float64))
    s = quat.about(floats(axis), theta)  # (n, 4)
    r = Rotation.from_quat(quat.mul(s, floats(pose_r.as_quat())))
    p = point + quat.rotate(s, floats(pose_p) - point)
    return r, floats(p)


def compose(a: Pose, b: Pose) -> Pose:
    """a * b: b expressed in a's frame, mapped to the frame a is expressed in."""
    qa = floats(a.orientation)
    return Pose(a.position + quat.rotate(qa, floats(b.position)), quat.mul(qa, floats(b.orientation)))


def inverse(a: Pose) -> Pose:
    qi = quat.conj(floats(a.orientation))
    return Pose(-quat.rotate(qi, floats(a.position)), qi)


def angle_between(r1: Rotation, r2: Rotation) -> FloatArray:
    """Geodesic angle of r1 * r2^-1 (rad); broadcasts over Rotation arrays."""
    return floats(quat.angle(quat.mul(floats(r1.as_quat()), quat.conj(floats(r2.as_quat())))))


def in_plane_basis(normal: np.ndarray) -> np.ndarray:
    """(2, 3): two unit vectors spanning the plane normal to `normal`, right-handed with it."""
    n = unit(normal)
    e1 = np.cross(n, [1.0, 0, 0] if abs(n[0]) < 0.9 else [0, 1.0, 0])
    e1 = unit(e1)
    return np.stack([e1, np.cross(n, e1)])
