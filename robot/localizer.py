"""The localization pipeline over a stream of contract measurements: validation (once, into typed
records), a small reorder buffer, odometry + gyro prediction, wheel-aware stationarity (bias update
and zero turn), fixes, divergence detection and recovery, and the fused trajectory (one entry per
measurement time, each with its `status`).

Measurements (contract v1 + v2): wheel_ticks, joint_states, odometry (a body twist held until the next
one), imu (rates, and an absolute orientation as a yaw source), marker, pose_fix, position_fix, scan
(against the configured map: correlative matching or AMCL), rf (the single-receiver method; the robot is
the emitter). A bad measurement raises a specific error naming its line and leaves the filter as it was.
With `"localizer": "amcl"` the pose is AMCL's (the EKF only carries it between scans with the odometry).

A Localizer pickles exactly (EKF, attitude filter, particles and their numpy Generator, buffers): a
restored one gives the same outputs for the same later inputs.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable
from typing import Any

import numpy as np

from .attitude import Attitude, StationaryDetector
from .config import FloatArray, RobotConfig
from .ekf import FilterNoise, PlanarEKF, wrap1
from .errors import OutOfOrder, RFGeometryError
from .health import DivergencePolicy, HealthMonitor, Hypothesis
from .measurements import (
    RANK,
    RF,
    Imu,
    JointStates,
    Marker,
    Measurement,
    Odometry,
    PoseFix,
    PositionFix,
    Scan,
    WheelTicks,
    parse_measurement,
)
from .odometry import WheelOdometry
from .trajectory import Status, Trajectory

GYRO_VAR = 1e-4  # (rad/s)^2: one gyro reading's variance, for the bias while stationary
IMU_YAW_VAR = 0.05**2  # rad^2: an IMU orientation's yaw variance when it gives none
GLOBAL_SEARCH_VARIANCE = 1.0  # m^2: a position prior this vague sends the next scan to a global search
SCAN_FLOOR = np.diag([1e-4, 1e-4, 1e-4])

QueueItem = tuple[float, int, int, Measurement, int | None]


class Localizer:
    """Feed measurements with `push` (validated at once) or typed records with `push_record`; read
    `trajectory` (a sequence of pose dicts), `pose()`, `status` and `events`; `flush` at the end.

    Measurements wait `buffer` seconds so that slightly late ones are still processed in time order
    (at one time: IMU first, then wheels and twists, then fixes); one older than what was already
    processed raises OutOfOrder. `trajectory_limit` keeps only the newest entries in memory."""

    def __init__(
        self,
        config: RobotConfig,
        noise: FilterNoise | None = None,
        gate: bool = True,
        buffer: float = 0.2,
        use_gyro: bool = True,
        filter_class: type[PlanarEKF] = PlanarEKF,
        trajectory_limit: int | None = None,
        divergence: DivergencePolicy | None = None,
        stationarity: StationaryDetector | None = None,
    ) -> None:
        self.config = config
        self.noise = noise or FilterNoise()
        self.ekf = filter_class(config.initial_pose.array(), config.initial_covariance, self.noise, gate)
        self.odometry = WheelOdometry(config) if config.has_wheels else None
        self.attitude = Attitude()
        self.detector = stationarity or StationaryDetector()
        self.health = HealthMonitor(divergence, lost=config.unknown_start)
        self.trajectory = Trajectory(trajectory_limit)
        self.buffer = buffer
        self.use_gyro = use_gyro
        imu = config.sensors.get("imu")
        self._imu_R: tuple[float, ...] | None = None
        self._imu_q: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)
        if imu is not None and (imu.roll or imu.pitch or imu.yaw):
            self._imu_R = tuple(float(v) for v in imu.rotation.ravel())
            from scipy.spatial.transform import Rotation

            qm = Rotation.from_matrix(imu.rotation).as_quat()
            self._imu_q = (float(qm[0]), float(qm[1]), float(qm[2]), float(qm[3]))
        on = self.noise.odometry
        self._k_dist, self._floor, self._k_gyro = on.k_dist, on.floor, self.noise.gyro  # for the hot path
        self._queue: deque[QueueItem] = deque()  # in (t, rank, arrival) order
        self._seq = 0
        self._newest = -math.inf
        self._done_t = -math.inf
        self._last_imu_t: float | None = None
        self._last_rate = 0.0
        self._gyro_integral = 0.0
        self._gyro_dt = 0.0
        self._walk_t: float | None = None  # time the bias walk was last applied
        # motion held between readings: wheels (a forward speed) or a twist (body velocities)
        self._wheel_speed = 0.0
        self._ticks_t: float | None = None
        self._motion_t: float | None = None
        self._ahead = 0.0  # distance already moved by that speed since the last wheel reading
        self._twist: tuple[float, float, float, float | None] | None = None
        self._twist_var: tuple[float, float, float] | None = None
        self._twist_t: float | None = None
        self._wheels_seen = False
        self._odom = np.zeros(3)  # the odometry frame's pose (AMCL's motion input)
        self._yaw_from_imu = not config.initial_pose_given and config.map is None
        self._grid: Any = None
        self.amcl: Any = None
        if config.map is not None and (config.localizer == "amcl" or config.scan_matcher == "amcl"):
            from .amcl import Amcl

            start = None if config.unknown_start else config.initial_pose.array()
            self.amcl = Amcl(self._map_grid(), config.amcl, start, config.initial_covariance)

    # --------------------------------------------------------------------------------- intake
    def check(self, m: Any, line: int | None = None) -> None:
        """Raise what `push` would raise for this measurement, without changing anything."""
        rec = parse_measurement(m, self.config, line)
        self._check_order(rec.t, line)

    def _check_order(self, t: float, line: int | None) -> None:
        if t < self._done_t:
            raise OutOfOrder(
                f"measurement at t = {t:g} s is older than the last processed one "
                f"({self._done_t:g} s) by more than the {self.buffer:g} s buffer.",
                line,
            )

    def push(self, m: Any, line: int | None = None) -> None:
        self.push_record(parse_measurement(m, self.config, line), line)

    def push_record(self, rec: Measurement, line: int | None = None) -> None:
        """A record from `parse_measurement` (validated): queue it and process what the buffer releases."""
        t = rec.t
        if t < self._done_t:
            self._check_order(t, line)
        rank = RANK.get(type(rec), 2)
        item = (t, rank, self._seq, rec, line)
        self._seq += 1
        q = self._queue
        last = q[-1] if q else None
        if last is None or t > last[0] or (t == last[0] and rank >= last[1]):  # in order (usual): at the end
            q.append(item)
        else:  # late: into its place, searched from the end (it is late by less than the buffer)
            i = len(q) - 1
            while i > 0 and q[i - 1][:2] > item[:2]:
                i -= 1
            q.insert(i, item)
        if t > self._newest:
            self._newest = t
        limit = self._newest - self.buffer
        while q and q[0][0] <= limit:
            self._process(q.popleft())

    def extend(self, records: Iterable[Measurement]) -> None:
        for r in records:
            self.push_record(r)

    def flush(self) -> None:
        q = self._queue
        while q:
            self._process(q.popleft())

    # ------------------------------------------------------------------------------ processing
    def _map_grid(self) -> Any:
        if self._grid is None and self.config.map is not None:
            from .grid import Grid

            self._grid = Grid(self.config.map)
        return self._grid

    def _process(self, item: QueueItem) -> None:
        t = item[0]
        m: Any = item[3]  # one of the records, told apart by its exact type (a NamedTuple)
        tm = type(m)
        if tm is Imu:
            self._imu(t, m)
        elif tm is WheelTicks or tm is JointStates:
            self._wheels(t, m)
        elif tm is Odometry:
            self._odometry(t, m)
        else:
            self._advance(t)
            self._fix(t, m)
        self._done_t = t
        self.trajectory.record(t, self.ekf.row(), self.health.code)

    def _heading(self) -> tuple[float, float, float]:
        """The turn since the last predict (rad), its variance and the gyro time it spans."""
        if self.use_gyro and self._last_imu_t is not None:
            dt = self._gyro_dt
            turn = self._gyro_integral
            self._gyro_integral = 0.0
            self._gyro_dt = 0.0
            return turn, self.noise.gyro * dt + 1e-12, dt
        return 0.0, 0.0, 0.0

    def _move(
        self, t: float, dx: float, dy: float, dz: float, dyaw: float, vdx: float, vdy: float, vyaw: float, gdt: float
    ) -> None:
        """One predict: a body displacement projected onto the plane through the attitude."""
        att = self.attitude
        if att.ready and (att.g0 or att.g1):  # tilted: Ry(pitch) Rx(roll) d, its planar part
            g0, g1, g2 = att.g0, att.g1, att.g2
            cp = math.sqrt(g1 * g1 + g2 * g2)
            if cp > 1e-9:
                sr, cr = g1 / cp, g2 / cp
                dx, dy = cp * dx - g0 * (sr * dy + cr * dz), cr * dy - sr * dz
        walk_t = self._walk_t
        walk = t - walk_t if walk_t is not None and t > walk_t else 0.0
        self._walk_t = t
        ekf = self.ekf
        if self.amcl is not None:  # the odometry frame moves the same way (AMCL's motion input)
            turn = dyaw - ekf.sb * gdt
            o = self._odom
            mid = o[2] + 0.5 * turn
            c, s = math.cos(mid), math.sin(mid)
            o[0] += c * dx - s * dy
            o[1] += s * dx + c * dy
            o[2] = wrap1(float(o[2] + turn))
        ekf.predict(dx, dy, dyaw, vdx, vdy, vyaw, gdt, walk)

    def _advance(self, t: float) -> None:
        """Bring the state to time t with the held motion (wheel speed or twist) and the gyro."""
        on = self.noise.odometry
        if self._twist is not None and not self._wheels_seen and self._twist_t is not None:
            dt = t - self._twist_t
            self._twist_t = t
            vx, vy, vz, wz = self._twist
            turn, vyaw, gdt = self._heading()
            if gdt == 0.0 and not (self.use_gyro and self._last_imu_t is not None):
                rate_var = self._twist_var[2] if self._twist_var else on.twist_rate
                turn, vyaw = (wz or 0.0) * dt, rate_var * dt * dt + on.floor
            sv = self._twist_var
            vx_var = (sv[0] if sv else on.twist_speed) * dt * dt + on.distance_var(vx * dt, 0.0)
            vy_var = (sv[1] if sv else on.twist_speed) * dt * dt + on.floor
            if dt > 0 or turn != 0.0:
                self._move(t, vx * dt, vy * dt, vz * dt, turn, vx_var, vy_var, vyaw, gdt)
            return
        if self.use_gyro and self._last_imu_t is not None:
            step = 0.0
            mt = self._motion_t
            if self._ticks_t is not None and mt is not None and t > mt:
                step = self._wheel_speed * (t - mt)
            self._motion_t = t
            gdt = self._gyro_dt
            if gdt > 0 or step != 0.0:
                turn = self._gyro_integral
                self._gyro_integral = 0.0
                self._gyro_dt = 0.0
                self._move(t, step, 0.0, 0.0, turn, on.distance_var(step, 0.0), 0.0, self.noise.gyro * gdt + 1e-12, gdt)
                self._ahead += step

    def _wheels(self, t: float, m: WheelTicks | JointStates) -> None:
        assert self.odometry is not None  # parse_measurement refuses wheels without a wheel config
        inc = self.odometry.ticks(m.left, m.right) if type(m) is WheelTicks else self.odometry.angles(m.left, m.right)
        self._wheels_seen = True
        if inc is None:
            self.detector.wheels(t, False)
            self._ticks_t = self._motion_t = t
            self._ahead = 0.0
            return
        dc, dphi = inc
        self.detector.wheels(t, dc != 0.0 or dphi != 0.0)
        on = self.noise.odometry
        rest = dc - self._ahead
        if self.use_gyro and self._last_imu_t is not None:
            turn, vyaw, gdt = self._heading()
            if gdt > 0 or rest != 0.0:
                self._move(t, rest, 0.0, 0.0, turn, on.distance_var(rest, dphi), 0.0, vyaw, gdt)
        elif rest != 0.0 or dphi != 0.0:
            self._move(t, rest, 0.0, 0.0, dphi, on.distance_var(rest, dphi), 0.0, on.turn_var(dc, dphi), 0.0)
        if self._ticks_t is not None and t - self._ticks_t > 1e-6:
            self._wheel_speed = dc / (t - self._ticks_t)
        self._ahead = 0.0
        self._ticks_t = self._motion_t = t

    def _odometry(self, t: float, m: Odometry) -> None:
        if self._wheels_seen:  # joint states drive the motion where both are fed
            return
        if self._twist_t is None:
            self._twist_t = t
        self._advance(t)
        self._twist = (m.vx, m.vy, m.vz, m.wz)
        self._twist_var = m.var
        self._twist_t = t
        self.detector.wheels(t, m.vx != 0.0 or m.vy != 0.0 or bool(m.wz))

    def _imu(self, t: float, m: Imu) -> None:
        gx, gy, gz, ax, ay, az = m.gx, m.gy, m.gz, m.ax, m.ay, m.az
        R = self._imu_R
        if R is not None:  # sensor frame -> base_link
            gx, gy, gz = (
                R[0] * gx + R[1] * gy + R[2] * gz,
                R[3] * gx + R[4] * gy + R[5] * gz,
                R[6] * gx + R[7] * gy + R[8] * gz,
            )
            ax, ay, az = (
                R[0] * ax + R[1] * ay + R[2] * az,
                R[3] * ax + R[4] * ay + R[5] * az,
                R[6] * ax + R[7] * ay + R[8] * az,
            )
        att = self.attitude
        att.update(t, gx, gy, gz, ax, ay, az)
        g1, g2 = att.g1, att.g2
        c2 = g1 * g1 + g2 * g2  # cos^2 pitch
        rate = (g1 * gy + g2 * gz) / c2 if c2 > 0.01 else gz  # the heading's rate (ZYX yaw)
        still = self.detector.imu(t, gx, gy, gz, ax, ay, az)
        last = self._last_imu_t
        if last is not None:
            dt = t - last
            if dt > 0 and not still:  # standing still the heading does not turn (zero angular rate)
                self._gyro_integral += 0.5 * (self._last_rate + rate) * dt
                self._gyro_dt += dt
        self._last_imu_t = t
        self._last_rate = rate
        if self.use_gyro:
            mt = self._motion_t
            if self.amcl is None and self._twist is None and self._ticks_t is not None and mt is not None and t > mt:
                # the hot path (100 times a second): the held wheel speed, as _advance and _move do it
                step = self._wheel_speed * (t - mt)
                self._motion_t = t
                gdt = self._gyro_dt
                if gdt > 0 or step != 0.0:
                    dx = step
                    if g1 or att.g0:
                        cp = math.sqrt(c2)
                        if cp > 1e-9:
                            dx = cp * step
                    turn = self._gyro_integral
                    self._gyro_integral = 0.0
                    self._gyro_dt = 0.0
                    walk_t = self._walk_t
                    walk = t - walk_t if walk_t is not None and t > walk_t else 0.0
                    self._walk_t = t
                    var_dx = self._k_dist * abs(step) + self._floor
                    self.ekf.predict(dx, 0.0, turn, var_dx, 0.0, self._k_gyro * gdt + 1e-12, gdt, walk)
                    self._ahead += step
            else:
                self._advance(t)
            if still:
                self.ekf.update_bias(rate, GYRO_VAR)
        if m.orientation is not None and self.config.ros.imu_orientation:
            self._imu_yaw(t, m)

    def _imu_yaw(self, t: float, m: Imu) -> None:
        """An absolute orientation (east-north-up) as a heading fix: base_link's yaw in the world."""
        assert m.orientation is not None
        x1, y1, z1, w1 = m.orientation
        x2, y2, z2, w2 = self._imu_q
        # q_world_base = q_world_imu * q_mount^-1
        x2, y2, z2 = -x2, -y2, -z2
        w = w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2
        x = w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2
        y = w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2
        z = w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2
        yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
        var = m.yaw_var if m.yaw_var is not None else IMU_YAW_VAR
        if self._yaw_from_imu:  # no initial pose: the first orientation sets the world frame's yaw
            self._yaw_from_imu = False
            x0 = self.ekf.x
            P = self.ekf.P
            P[2, :] = 0.0
            P[:, 2] = 0.0
            P[2, 2] = var
            self.ekf.set_state(np.array([x0[0], x0[1], yaw, x0[3]]), P)
            return
        if self.config.initial_pose_given:
            yaw = wrap1(yaw + self.config.imu_yaw_offset)
        self.ekf.update_heading(yaw, var)

    # ------------------------------------------------------------------------------------ fixes
    def _fix(self, t: float, m: Measurement) -> None:
        ekf = self.ekf
        hyp: Hypothesis | None = None
        if type(m) is Marker:
            mk = self.config.markers[m.marker_id].array()
            ok = ekf.update_marker(np.array([m.x, m.y, m.yaw]), m.cov, mk)
            if not ok:
                hyp = self._hypothesis(t, *_pose_from_marker(mk, m))
        elif type(m) is PoseFix:
            z = np.array([m.x, m.y, m.yaw])
            ok = ekf.update_pose(z, m.cov)
            if not ok:
                hyp = self._hypothesis(t, z, m.cov)
        elif type(m) is PositionFix:
            ok = ekf.update_position(np.array([m.x, m.y]), m.cov)
        elif type(m) is Scan:
            got = self._scan(t, m)
            if got is None:
                return
            ok, hyp = got
        elif type(m) is RF:
            from .rf import localize, parse_request

            try:
                fix = localize(**parse_request(m.request, self._map_grid()))
            except RFGeometryError:
                ekf.stats.count("rf", False)
                return
            ok = ekf.update_position(fix.position, fix.covariance, source="rf")
        else:  # pragma: no cover - parse_measurement makes only the types above
            return
        if self.health.fix(t, ok, ekf.last_nis, ekf.last_dof, hyp):
            self._recover(t)

    def _hypothesis(self, t: float, pose: FloatArray, cov: FloatArray) -> Hypothesis:
        return Hypothesis(t, np.asarray(pose, float), np.asarray(cov, float), self.ekf.x[:3])

    def _recover(self, t: float) -> None:
        """Divergence declared: re-initialise from consistent fixes, else widen the covariance."""
        if not self.health.policy.enabled:
            return
        got = self.health.consistent(self.ekf.x[:3])
        if got is not None:
            mean, cov, n = got
            if self.ekf.reset(mean, cov):
                self.health.reinitialised(t, n)
                return
        p = self.health.policy
        self.ekf.inflate(p.inflate_position, p.inflate_yaw)

    def _scan_points(self, m: Scan, ranges: FloatArray | None = None) -> FloatArray:
        from .scan import scan_points

        return scan_points(
            m.angle_min,
            m.angle_increment,
            m.ranges if ranges is None else ranges,
            m.range_max,
            self.config.sensors.get("lidar"),
            m.range_min,
        )

    def _scan(self, t: float, m: Scan) -> tuple[bool, Hypothesis | None] | None:
        ekf = self.ekf
        pts = self._scan_points(m)
        if len(pts) < 5:  # nothing to match (every beam out of range, or no return)
            ekf.stats.count("scan_empty", False)
            return None
        if self.amcl is not None:
            est = self.amcl.update(self._odom.copy(), pts)
            if est is None:  # not moved enough since the last update (nav2's update_min_d / _a)
                return None
            pose, cov, unimodal = est
            if self.config.localizer == "amcl":
                ekf.reset(pose, cov + SCAN_FLOOR * 1e-2)
                if unimodal:
                    if self.health.status == "lost":
                        self.health.global_fix(t, "the particle cloud converged")
                    else:
                        self.health.fix(t, True, 0.0, 0, None)
                else:
                    self.health.set(t, "lost", "the particle cloud is multimodal")
                return None
            if not unimodal:  # a multimodal cloud is not a fix
                ekf.stats.count("amcl_multimodal", False)
                return None
            ok = ekf.update_pose(pose, cov + SCAN_FLOOR, source="amcl")
            return ok, None if ok else self._hypothesis(t, pose, cov + SCAN_FLOOR)
        from .scan import global_search, match

        try:
            P = ekf.P
            if P[0, 0] + P[1, 1] > GLOBAL_SEARCH_VARIANCE:  # lost or an unknown start
                res = global_search(self._map_grid(), pts)
                ekf.reset(res.pose, res.covariance + SCAN_FLOOR)
                ekf.stats.count("scan_global", True)
                self.health.global_fix(t, "a global scan match")
                return None
            res = match(self._map_grid(), pts, ekf.x[:3])
        except ValueError:
            ekf.stats.count("scan", False)
            return None
        ok = ekf.update_pose(res.pose, res.covariance + SCAN_FLOOR, source="scan")
        return ok, None

    # ----------------------------------------------------------------------------------- output
    @property
    def status(self) -> Status:
        return self.health.status

    @property
    def events(self) -> list[dict[str, Any]]:
        """What happened when: every status change with its time and reason."""
        return self.health.events

    @property
    def stats(self) -> Any:
        return self.ekf.stats

    def trajectory_since(self, index: int) -> list[dict[str, Any]]:
        """The trajectory entries with absolute index >= index (see `trajectory.total`)."""
        return self.trajectory.since(index)

    @property
    def roll_pitch(self) -> tuple[float, float] | None:
        """The IMU's roll and pitch (rad) from the AHRS, if any IMU sample came."""
        return self.attitude.roll_pitch()

    def pose(self) -> dict[str, Any]:
        x = self.ekf.x
        return {
            "t": self._done_t if self._done_t > -math.inf else None,
            "x": float(x[0]),
            "y": float(x[1]),
            "yaw": float(x[2]),
            "covariance": self.ekf.P[:3, :3].tolist(),
            "status": self.health.status,
        }


def _pose_from_marker(marker: FloatArray, m: Marker) -> tuple[FloatArray, FloatArray]:
    """The robot pose a marker sighting implies (its world pose known), with its covariance."""
    yaw = wrap1(float(marker[2]) - m.yaw)
    c, s = math.cos(yaw), math.sin(yaw)
    pos = np.array([marker[0] - (c * m.x - s * m.y), marker[1] - (s * m.x + c * m.y), yaw])
    # d(pos)/d(z): -R for (zx, zy); dR/dyaw z * (-1) * (-1) for zyaw
    J = np.array([[-c, s, -(s * m.x + c * m.y)], [-s, -c, c * m.x - s * m.y], [0.0, 0.0, -1.0]])
    return pos, J @ m.cov @ J.T
