"""Small rigid-motion helpers on scipy Rotations and numpy vectors (world frame, metres, radians)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from cadloc.cad.model import Pose


def unit(v: np.ndarray) -> np.ndarray:
    v = np.asarray(v, float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def rotation_between(a: np.ndarray, b: np.ndarray) -> Rotation:
    """The smallest rotation taking unit vector a onto unit vector b (a half turn if antiparallel)."""
    a, b = unit(a), unit(b)
    c = np.cross(a, b)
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
    pose_r: Rotation, pose_p: np.ndarray, point: np.ndarray, axis: np.ndarray, theta: np.ndarray | float
) -> tuple[Rotation, np.ndarray]:
    """Rotate the pose (R, p) about the world line (point, axis) by theta (scalar or (n,) array)."""
    theta = np.atleast_1d(np.asarray(theta, float))
    rot = Rotation.from_rotvec(np.outer(theta, axis))
    r = rot * pose_r
    p = point + rot.apply(np.asarray(pose_p) - point)
    return r, p


def compose(a: Pose, b: Pose) -> Pose:
    """a * b: b expressed in a's frame, mapped to the frame a is expressed in."""
    return Pose(a.position + a.rotation.apply(np.array(b.position)), (a.rotation * b.rotation).as_quat())


def inverse(a: Pose) -> Pose:
    inv = a.rotation.inv()
    return Pose(-inv.apply(np.array(a.position)), inv.as_quat())


def angle_between(r1: Rotation, r2: Rotation) -> np.ndarray:
    """Geodesic angle of r1 * r2^-1 (rad); broadcasts over Rotation arrays."""
    return (r1 * r2.inv()).magnitude()


def in_plane_basis(normal: np.ndarray) -> np.ndarray:
    """(2, 3): two unit vectors spanning the plane normal to `normal`, right-handed with it."""
    n = unit(normal)
    e1 = np.cross(n, [1.0, 0, 0] if abs(n[0]) < 0.9 else [0, 1.0, 0])
    e1 = unit(e1)
    return np.stack([e1, np.cross(n, e1)])
