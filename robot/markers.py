"""Fixes from known markers: the marker pose in the robot frame, from the log or from camera images.

Images go through OpenCV's ArUco detector and `solvePnP` with SOLVEPNP_IPPE_SQUARE (the marker's four
corners, its side length known). The camera (OpenCV frame: x right, y down, z forward) is mounted on the
robot at a planar pose (x, y, yaw) and height; a marker's planar pose in the robot frame is its centre
and the heading of its outward normal (the marker's +z, towards whoever reads it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

# robot (x forward, y left, z up) <- camera (x right, y down, z forward)
R_ROBOT_CAMERA = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


@dataclass(frozen=True)
class MarkerSighting:
    marker_id: int
    rvec: np.ndarray  # marker -> camera rotation vector (OpenCV)
    tvec: np.ndarray  # marker centre in the camera frame (m)


def detect_markers(
    image: np.ndarray,
    camera_matrix: np.ndarray,
    dist_coeffs: np.ndarray,
    marker_length: float,
    dictionary: str = "DICT_4X4_50",
) -> list[MarkerSighting]:
    """ArUco markers in a grey or BGR image, each with its pose in the camera frame."""
    import cv2

    grey = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    det = cv2.aruco.ArucoDetector(
        cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary)), cv2.aruco.DetectorParameters()
    )
    corners, ids, _ = det.detectMarkers(grey)
    if ids is None:
        return []
    h = marker_length / 2
    obj = np.array([[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0]], np.float32)  # IPPE_SQUARE order
    out = []
    for c, i in zip(corners, ids.ravel(), strict=True):
        ok, rvec, tvec = cv2.solvePnP(
            obj, c.reshape(4, 2).astype(np.float32), camera_matrix, dist_coeffs, flags=cv2.SOLVEPNP_IPPE_SQUARE
        )
        if ok:
            out.append(MarkerSighting(int(i), rvec.ravel(), tvec.ravel()))
    return out


def marker_in_robot_frame(
    s: MarkerSighting, camera_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
) -> tuple[float, float, float]:
    """(x, y, yaw) of the marker in the robot frame; `camera_pose` the camera's planar mounting."""
    cx, cy, cyaw = camera_pose
    mount = Rotation.from_euler("z", cyaw).as_matrix() @ R_ROBOT_CAMERA
    p = mount @ s.tvec + [cx, cy, 0.0]
    normal = mount @ Rotation.from_rotvec(s.rvec).as_matrix()[:, 2]
    return float(p[0]), float(p[1]), float(np.arctan2(normal[1], normal[0]))
