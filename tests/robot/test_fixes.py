"""Fixes: ArUco markers in a rendered image, LiDAR scans against a grid map, the single-receiver RF method."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cadloc.robot.config import GridMap
from cadloc.robot.errors import InvalidMeasurement, RFGeometryError
from cadloc.robot.grid import Grid, markov_map
from cadloc.robot.markers import R_ROBOT_CAMERA, MarkerSighting, detect_markers, marker_in_robot_frame
from cadloc.robot.rf import cast_segments, fix_to_dict, localize, parse_request, range_from_path
from cadloc.robot.rf_experiment import run_rf_experiment
from cadloc.robot.scan import global_search, match, scan_points


def test_aruco_marker_pose_from_a_rendered_image():
    import cv2
    from scipy.spatial.transform import Rotation

    K = np.array([[600.0, 0, 320], [0, 600, 240], [0, 0, 1]])
    dist = np.zeros(5)
    size = 0.10
    # the marker 0.8 m ahead of the camera, turned 20 degrees about the camera's vertical axis
    r_cm = Rotation.from_euler("y", 200, degrees=True)  # its +z faces back towards the camera
    t_cm = np.array([0.05, -0.02, 0.8])
    tile = cv2.aruco.generateImageMarker(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50), 7, 200)
    tile = cv2.copyMakeBorder(tile, 40, 40, 40, 40, cv2.BORDER_CONSTANT, value=255)
    h = size / 2 * 280 / 200  # the white border widens the tile
    corners3 = np.array([[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0]])
    img_pts, _ = cv2.projectPoints(corners3, r_cm.as_rotvec(), t_cm, K, dist)
    src = np.float32([[0, 0], [279, 0], [279, 279], [0, 279]])
    H = cv2.getPerspectiveTransform(src, img_pts.reshape(4, 2).astype(np.float32))
    image = cv2.warpPerspective(tile, H, (640, 480), borderValue=255)
    [s] = detect_markers(image, K, dist, size)
    assert s.marker_id == 7
    assert np.allclose(s.tvec, t_cm, atol=0.01)
    x, y, yaw = marker_in_robot_frame(s, camera_pose=(0.2, 0.0, 0.0))
    expected = R_ROBOT_CAMERA @ t_cm + [0.2, 0, 0]
    normal = R_ROBOT_CAMERA @ r_cm.as_matrix()[:, 2]
    assert abs(x - expected[0]) < 0.01 and abs(y - expected[1]) < 0.01
    assert abs(yaw - math.atan2(normal[1], normal[0])) < math.radians(2)


def test_marker_frame_conversion_is_exact():
    s = MarkerSighting(1, np.array([0.0, math.pi, 0.0]), np.array([0.0, 0.0, 2.0]))  # straight ahead, facing us
    x, y, yaw = marker_in_robot_frame(s, (0.0, 0.0, math.pi / 2))  # camera looking left
    assert x == pytest.approx(0.0, abs=1e-12) and y == pytest.approx(2.0) and yaw == pytest.approx(-math.pi / 2)


def _room():
    occ = np.zeros((120, 160), bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    occ[30:60, 40:45] = True  # a pillar and a wall stub make it asymmetric
    occ[90:119, 120:124] = True
    return Grid(GridMap(occ, 0.05, (0.0, 0.0, 0.0)))


def _scan(grid, pose, n=360):
    ang = np.linspace(-math.pi, math.pi, n, endpoint=False)
    r = np.array([grid.cast(pose[:2], pose[2] + a, 10.0) for a in ang])
    return {
        "angle_min": -math.pi,
        "angle_increment": 2 * math.pi / n,
        "range_max": 10.0,
        "ranges": np.where(np.isfinite(r), r, 20.0).tolist(),
    }


def test_scan_matching_recovers_the_pose_locally_and_globally():
    grid = _room()
    true = np.array([3.1, 2.2, 0.4])
    s = _scan(grid, true)
    pts = scan_points(s["angle_min"], s["angle_increment"], s["ranges"], s["range_max"])
    m = match(grid, pts, true + [0.15, -0.12, 0.1])
    assert np.linalg.norm(m.pose[:2] - true[:2]) < 0.03 and abs(m.pose[2] - true[2]) < math.radians(1.5)
    assert np.all(np.linalg.eigvalsh(m.covariance) > 0)
    g = global_search(grid, pts)
    assert np.linalg.norm(g.pose[:2] - true[:2]) < 0.05 and abs(g.pose[2] - true[2]) < math.radians(3)


def test_rf_range_formula_and_exact_geometry():
    rec, em = np.array([0.0, 0.0]), np.array([10.0, 0.0])
    wall = np.array([[[-5.0, 4.0], [20.0, 4.0]]])  # a wall along y = 4
    mirror = np.array([em[0], 8.0])  # the emitter's image in the wall
    bearing = math.atan2(mirror[1], mirror[0])
    d = cast_segments(rec, bearing, wall)
    p = rec + d * np.array([math.cos(bearing), math.sin(bearing)])
    dr = np.linalg.norm(em - p) + d - 10.0
    assert range_from_path(d, dr, bearing) == pytest.approx(10.0, rel=1e-12)
    fix = localize(rec, 0.0, [{"bearing": bearing, "path_difference": dr}], lambda b: cast_segments(rec, b, wall))
    assert np.allclose(fix.position, em, atol=1e-9)
    assert fix.covariance.shape == (2, 2) and np.all(np.linalg.eigvalsh(fix.covariance) > 0)


def test_rf_drops_near_degenerate_paths_and_weights_the_rest():
    rec = np.array([0.0, 0.0])
    walls = np.array([[[-5.0, 4.0], [30.0, 4.0]], [[-5.0, -6.0], [30.0, -6.0]]])
    em = np.array([10.0, 0.0])
    paths = []
    for y in (8.0, -12.0):  # images in the two walls
        b = math.atan2(y, 10.0)
        d = cast_segments(rec, b, walls)
        p = d * np.array([math.cos(b), math.sin(b)])
        paths.append({"bearing": b, "path_difference": np.linalg.norm(em - p) + d - 10.0})
    near = 0.002  # a path almost along the line of sight
    paths.append({"bearing": near, "path_difference": 1e-5})
    req = {
        "receiver": [0, 0],
        "los_bearing": 0.0,
        "paths": paths,
        "reflectors": walls.tolist(),
        "angle_sigma": math.radians(0.5),
        "path_difference_sigma": 0.05,
    }
    fix = localize(**parse_request(req))
    used = [p.used for p in fix.paths]
    assert used == [True, True, False]
    assert abs(sum(p.weight for p in fix.paths) - 1) < 1e-12 and fix.paths[2].weight == 0
    assert np.allclose(fix.position, em, atol=1e-6)
    with pytest.raises(RFGeometryError):
        localize(rec, 0.0, [paths[2]], lambda b: cast_segments(rec, b, walls))
    with pytest.raises(InvalidMeasurement, match="delay"):
        parse_request({**req, "paths": [{"bearing": 0.1}]})


def test_markov_maps_and_the_rf_experiment_without_noise_is_exact():
    m = markov_map((270, 270), np.random.default_rng(0))
    assert 0.03 < m.occupied.mean() < 0.3
    res = run_rf_experiment(runs=200, seed=3, angles_deg=(0.0, 1.0), delays_px=(0.0, 0.25))
    zero = res["points"][0]
    assert zero["angle_sigma_deg"] == 0 and zero["delay_sigma_px"] == 0
    assert zero["max_abs"] < 1e-9 and zero["kept"] >= 0.95 * zero["runs"]
    noisy = res["points"][-1]
    assert noisy["sigma_r_over_R"] > 0 and noisy["bound"] > 0


def test_scans_in_the_log_localize_a_robot_with_an_unknown_start():
    from cadloc.robot.config import encode_map_image, parse_config
    from cadloc.robot.localizer import Localizer

    grid = _room()
    cfg = parse_config(
        {
            "id": "lidar-bot",
            "wheel_radius": 0.05,
            "wheel_base": 0.3,
            "ticks_per_rev": 1000,
            "map": {"image": encode_map_image(grid.occ), "resolution": 0.05, "origin": [0, 0, 0]},
        }
    )
    loc = Localizer(cfg)
    true = np.array([5.2, 3.7, -1.1])
    loc.push({"t": 0.0, "type": "scan", **_scan(grid, true)})
    loc.push({"t": 1.0, "type": "scan", **_scan(grid, true)})
    loc.flush()
    assert loc.ekf.stats.accepted.get("scan_global") == 1 and loc.ekf.stats.accepted.get("scan") == 1
    assert np.linalg.norm(loc.ekf.x[:2] - true[:2]) < 0.05 and abs(loc.ekf.x[2] - true[2]) < math.radians(2)
    assert loc.ekf.P[0, 0] < 1e-2


def _reflected(rec, em, wall_y):
    """The bearing and path difference of the path reflected by a wall along y = wall_y."""
    mirror = np.array([em[0], 2 * wall_y - em[1]])
    b = math.atan2(mirror[1] - rec[1], mirror[0] - rec[0])
    seg = np.array([[[-100.0, wall_y], [200.0, wall_y]]])
    d = cast_segments(rec, b, seg)
    p = rec + d * np.array([math.cos(b), math.sin(b)])
    return b, float(np.linalg.norm(em - p) + d - np.linalg.norm(em - rec)), seg


@pytest.mark.parametrize(
    "sigmas",
    [
        {},
        {"angle_sigma": 0.0, "path_difference_sigma": 0.0},
        {"angle_sigma": 0.2, "path_difference_sigma": 5.0},
        {"delay_sigma": 1e-6},
    ],
)
def test_rf_answers_honestly_when_every_path_is_degenerate(sigmas):
    rec, em = np.array([0.0, 0.0]), np.array([40.0, 0.0])
    b, dr, seg = _reflected(rec, em, 0.6)  # a reflection almost along the line of sight
    req = {
        "receiver": [0, 0],
        "los_bearing": 0.0,
        "paths": [{"bearing": b, "path_difference": dr}],
        "reflectors": seg.tolist(),
        **sigmas,
    }
    fix = localize(**parse_request(req))
    assert np.abs(fix.position - em).max() < 1e-9  # noise-free geometry is exact, whatever the sigmas
    if not sigmas or sigmas.get("angle_sigma") == 0.2 or "delay_sigma" in sigmas:
        p = fix.paths[0]
        assert fix.degenerate and p.degenerate and p.sigma / p.range > 0.25 and p.used and p.weight == 1.0
        assert np.linalg.eigvalsh(fix.covariance).max() > (0.25 * 40) ** 2  # an honest, large covariance
        doc = fix_to_dict(fix)
        assert (
            doc["degenerate"] is True
            and doc["paths"][0]["degenerate"] is True
            and "near-degenerate" in doc["paths"][0]["reason"]
        )
    else:  # no noise: nothing is degenerate, the covariance is zero
        assert not fix.degenerate and np.abs(fix.covariance).max() == 0.0


def test_rf_mixes_only_the_paths_that_pass_and_refuses_only_when_no_path_gives_a_range():
    rec, em = np.array([0.0, 0.0]), np.array([10.0, 0.0])
    good = _reflected(rec, em, 4.0)
    bad = _reflected(rec, em, 0.15)
    seg = np.concatenate([good[2], bad[2]])
    seg[1, :, 1] = 0.15  # both walls, the near one short enough not to shadow the far one's point
    seg[1, :, 0] = [5.0, 200.0]
    paths = [{"bearing": good[0], "path_difference": good[1]}, {"bearing": bad[0], "path_difference": bad[1]}]
    fix = localize(rec, 0.0, paths, lambda x: cast_segments(rec, x, seg))
    assert [p.used for p in fix.paths] == [True, False] and fix.paths[1].degenerate and not fix.degenerate
    assert np.abs(fix.position - em).max() < 1e-9
    with pytest.raises(RFGeometryError, match="no reflector on the bearing"):
        localize(rec, 0.0, [{"bearing": -2.0, "path_difference": 1.0}], lambda x: cast_segments(rec, x, seg))
    with pytest.raises(InvalidMeasurement, match="receiver"):
        parse_request({"receiver": [10**400, 0], "los_bearing": 0, "paths": paths, "reflectors": seg.tolist()})
