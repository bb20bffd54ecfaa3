"""Leg and IMU odometry: where the rover is at each frame, and how sure of it.

Distance from the legs: each side's tripod revolutions times the stride, less the expected slip;
the two sides' mean moves the rover along its own forward axis (turning on the spot moves them
in opposite directions: no distance). Attitude from the IMU by a complementary filter: the gyro,
less its bias, integrates the rotation; the accelerometer pulls pitch and roll slowly toward
gravity. A complementary filter rather than an EKF: the accelerometer's errors on a walking
rover are gait jerks, neither white nor modelled, and yaw is not observable from it at all, so
a filter with a time constant says what is known without a noise model the data cannot support.
The gyro bias is the mean rate while the legs stand still (before the walk, and at every stop).

Incremental and causal, as on the rover: rows are added as they arrive (a whole log at once for a
recorded clip, a few rows per request for ``opal serve``); ``pose_at(t)`` integrates the rows up
to ``t`` in time order and then drops them, so the state does not grow with the walk (only the
rows not yet integrated are kept, capped for a streaming source).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from mapping.config import OdometryConfig
from tracking.models import Pose

NO_ODOMETRY = "no odometry: tracking in the rover frame, the pose held at the start"
MAX_PENDING_ROWS = 100_000  # rows added but not yet integrated (about half an hour of IMU at 50 Hz)


@dataclass(frozen=True, slots=True, kw_only=True)
class FramePose:
    """The pose at a frame and whether it had to be predicted (odometry gap: status 12)."""

    pose: Pose
    stale: bool
    distance_m: float  # walked since the start of the logs
    note: str = ""  # why it is stale, for the report


@dataclass(slots=True)
class OdometryState:
    """Everything the integration remembers: the same size whatever the length of the walk, plus
    the rows added but not integrated yet (newer than the last pose asked for)."""

    imu_t0: float | None = None  # the first IMU sample
    imu_t: float | None = None  # the last IMU sample integrated
    R: np.ndarray = field(default_factory=lambda: np.eye(3))  # rover -> odometry frame
    bias_sum: np.ndarray = field(default_factory=lambda: np.zeros(3))  # gyro sums while standing
    bias_count: int = 0
    pending_sum: np.ndarray = field(default_factory=lambda: np.zeros(3))  # gyro since the last legs row
    pending_count: int = 0
    walk: float = 0.0  # heading variance from the gyro noise's random walk
    turned: float = 0.0  # radians turned (gyro scale error)
    yaw_var: float = 0.0
    legs_t: float | None = None  # the last legs row integrated
    legs_left: float = 0.0
    legs_right: float = 0.0
    position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    position_cov: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    lateral_sigma: float = 0.0
    distance: float = 0.0
    T_world_odo: np.ndarray | None = None  # fixed by the first pose asked for
    world_cov0: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    world_yaw_var0: float = 0.0
    legs_rows: np.ndarray = field(default_factory=lambda: np.empty((0, 3)))  # added, not yet integrated
    imu_rows: np.ndarray = field(default_factory=lambda: np.empty((0, 7)))  # t, gyro xyz, accel xyz

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (arrays as nested lists)."""
        return {f.name: _plain(getattr(self, f.name)) for f in dataclasses.fields(self)}

    @staticmethod
    def from_dict(data: dict[str, Any]) -> OdometryState:
        """The state of :meth:`to_dict`.

        Raises:
            ValueError: When a field is missing, unknown or malformed.
        """
        names = {f.name for f in dataclasses.fields(OdometryState)}
        if not isinstance(data, dict) or set(data) != names:
            raise ValueError(f"odometry state must have exactly the fields {sorted(names)}")
        defaults = OdometryState()
        values = {}
        for name in names:
            value, default = data[name], getattr(defaults, name)
            if isinstance(default, np.ndarray) or name == "T_world_odo":
                if value is None and name == "T_world_odo":
                    values[name] = None
                    continue
                array = np.array(value, dtype=np.float64)
                shape = (4, 4) if name == "T_world_odo" else default.shape
                if name.endswith("_rows") and array.size == 0:
                    array = array.reshape(default.shape)
                if name.endswith("_rows") and array.ndim == 2 and array.shape[1] == default.shape[1]:
                    shape = array.shape  # any number of rows
                if array.shape != shape or not np.all(np.isfinite(array)):
                    raise ValueError(f"odometry state {name}: must be {shape} finite numbers")
                values[name] = array
            elif value is None:
                if name not in ("imu_t0", "imu_t", "legs_t"):
                    raise ValueError(f"odometry state {name}: must be a number")
                values[name] = None
            else:
                values[name] = int(value) if name.endswith("count") else float(value)
        return OdometryState(**values)


class Odometry:
    """Integrates leg and IMU rows as they come; ``pose_at(t)`` returns the causal world pose.

    The world is the odometry frame at the first ``pose_at`` (the first frame): the rover there.

    Example:
        odometry = Odometry(OdometryConfig())
        odometry.add_legs(t_s, left_rev, right_rev); odometry.add_imu(t_s, gyro, accel)
        frame_pose = odometry.pose_at(t_s)
    """

    def __init__(self, config: OdometryConfig, state: OdometryState | None = None, *,
                 max_pending_rows: int | None = MAX_PENDING_ROWS) -> None:
        self.config = config
        self.max_pending_rows = max_pending_rows  # None: no cap (a recorded log, added whole)
        self.state = state if state is not None else OdometryState()

    @staticmethod
    def from_logs(legs, imu, config: OdometryConfig, *, t_world_s: float) -> Odometry:
        """An odometry holding whole logs, its world fixed at ``t_world_s`` (a clip's first frame).

        Raises:
            ValueError: When a log has fewer than two rows.
        """
        if np.asarray(legs.t_s).size < 2 or np.asarray(imu.t_s).size < 2:
            raise ValueError("the odometry and IMU logs need at least two rows each")
        odometry = Odometry(config, max_pending_rows=None)
        odometry.add_legs(legs.t_s, legs.left_rev, legs.right_rev)
        odometry.add_imu(imu.t_s, imu.gyro_rad_s, imu.accel_m_s2)
        odometry.pose_at(t_world_s)
        return odometry

    # -- input ---------------------------------------------------------------------------------

    def add_legs(self, t_s, left_rev, right_rev) -> None:
        """Append leg rows (cumulative revolutions per side).

        Raises:
            ValueError: Rows not finite, not increasing in time, older than rows already
                integrated, or more than MAX_PENDING_ROWS waiting.
        """
        rows = np.column_stack([np.asarray(t_s, dtype=np.float64).ravel(),
                                np.asarray(left_rev, dtype=np.float64).ravel(),
                                np.asarray(right_rev, dtype=np.float64).ravel()])
        s = self.state
        s.legs_rows = _append(s.legs_rows, rows, s.legs_rows[-1, 0] if len(s.legs_rows) else s.legs_t, "odometry",
                              self.max_pending_rows)

    def add_imu(self, t_s, gyro_rad_s, accel_m_s2) -> None:
        """Append IMU rows (gyro rad/s and accelerometer m/s², rover frame; (N, 3) each).

        Raises:
            ValueError: As :meth:`add_legs`.
        """
        t = np.asarray(t_s, dtype=np.float64).reshape(-1, 1)
        gyro = np.asarray(gyro_rad_s, dtype=np.float64).reshape(-1, 3)
        accel = np.asarray(accel_m_s2, dtype=np.float64).reshape(-1, 3)
        if not t.shape[0] == gyro.shape[0] == accel.shape[0]:
            raise ValueError(f"imu rows: {t.shape[0]} times, {gyro.shape[0]} gyro, {accel.shape[0]} accel")
        s = self.state
        s.imu_rows = _append(s.imu_rows, np.hstack([t, gyro, accel]),
                             s.imu_rows[-1, 0] if len(s.imu_rows) else s.imu_t, "imu",
                             self.max_pending_rows)

    # -- output --------------------------------------------------------------------------------

    def pose_at(self, t_s: float) -> FramePose:
        """The world pose at ``t_s`` from the rows up to ``t_s``; stale when the legs' last row is
        older than ``max_gap_s`` (the pose then holds the last position: predicted).

        Times must not go back: rows up to ``t_s`` are integrated and dropped.
        """
        s, c = self.state, self.config
        latest = max((v for v in (s.imu_t, s.legs_t) if v is not None), default=None)
        if latest is not None and t_s < latest:
            raise ValueError(f"pose asked at {t_s:.3f} s, but rows up to {latest:.3f} s are integrated")
        self._integrate_until(t_s)
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = s.R, s.position
        if s.T_world_odo is None:
            s.T_world_odo = np.linalg.inv(T)
            s.world_cov0, s.world_yaw_var0 = s.position_cov.copy(), s.yaw_var
        R0 = s.T_world_odo[:3, :3]
        cov = R0 @ (s.position_cov - s.world_cov0) @ R0.T
        cov = 0.5 * (cov + cov.T) + np.eye(3) * 1e-8
        yaw_var = max(s.yaw_var - s.world_yaw_var0, 0.0)
        note = ""
        if s.legs_t is None:
            stale, note = True, NO_ODOMETRY
        else:
            gap = t_s - s.legs_t
            stale = bool(gap > c.max_gap_s)
            if stale:  # unknown motion since the last row: a stride of doubt a second
                cov = cov + np.eye(3) * (c.stride_m * gap) ** 2
                note = f"odometry {gap:.2f} s old: the pose is predicted"
        return FramePose(pose=Pose(T_world_rover=s.T_world_odo @ T, position_covariance_m2=cov,
                                   yaw_variance_rad2=yaw_var),
                         stale=stale, distance_m=float(s.distance), note=note)

    # -- integration ---------------------------------------------------------------------------

    def _integrate_until(self, t_s: float) -> None:
        legs, imu = self.state.legs_rows, self.state.imu_rows
        n_legs = int(np.searchsorted(legs[:, 0], t_s, side="right"))
        n_imu = int(np.searchsorted(imu[:, 0], t_s, side="right"))
        i = j = 0
        while i < n_legs or j < n_imu:
            if j < n_imu and (i >= n_legs or imu[j, 0] <= legs[i, 0]):  # IMU first on a tie
                self._imu_row(imu[j])
                j += 1
            else:
                self._legs_row(legs[i])
                i += 1
        self.state.legs_rows, self.state.imu_rows = legs[n_legs:], imu[n_imu:]

    def _imu_row(self, row: np.ndarray) -> None:
        s, c = self.state, self.config
        t, gyro, accel = float(row[0]), row[1:4], row[4:7]
        if s.imu_t is None:  # the first attitude: level it on the accelerometer, heading 0
            s.imu_t0 = s.imu_t = t
            s.R = _tilt_from_gravity(accel, yaw=0.0)
            return
        dt = t - s.imu_t
        bias = s.bias_sum / s.bias_count if s.bias_count else np.zeros(3)
        omega = gyro - bias
        R = s.R @ _exp(omega * dt)
        s.turned += abs(float(omega[2])) * dt
        # tilt correction: rotate toward the measured gravity, keeping the heading
        target = _tilt_from_gravity(accel, yaw=float(np.arctan2(R[1, 0], R[0, 0])))
        s.R = _blend(R, target, min(1.0, dt / c.tilt_time_constant_s))
        # heading variance: the bias estimate's error over the elapsed time, the noise's random
        # walk, and the gyro's scale error over the angle turned
        bias_sigma = c.gyro_noise_rad_s / np.sqrt(max(s.bias_count, 1))
        s.walk += (c.gyro_noise_rad_s * dt) ** 2
        s.yaw_var = float((bias_sigma * (t - s.imu_t0)) ** 2 + s.walk + (c.turn_scale_sigma * s.turned) ** 2)
        s.imu_t = t
        # standing or not is known when the legs row closing this interval comes
        s.pending_sum = s.pending_sum + gyro
        s.pending_count += 1

    def _legs_row(self, row: np.ndarray) -> None:
        s, c = self.state, self.config
        t, left, right = (float(v) for v in row)
        if s.legs_t is not None:
            dt = t - s.legs_t
            d_left, d_right = left - s.legs_left, right - s.legs_right
            # standing: neither side's legs move (turning on the spot moves both, oppositely)
            if max(abs(d_left), abs(d_right)) < c.standing_rev_per_s * dt:
                s.bias_sum = s.bias_sum + s.pending_sum
                s.bias_count += s.pending_count
            step = 0.5 * (d_left + d_right) * c.stride_m * (1.0 - c.slip)
            if step != 0.0:
                R = s.R
                s.position = s.position + R[:, 0] * step
                ds = abs(step)
                # slip is correlated over a stride: along-track variance grows with distance; a
                # heading error is a bias: the sideways error grows with distance times it
                yaw_sigma = float(np.sqrt(s.yaw_var))
                along = c.slip_sigma**2 * ds * c.stride_m
                sideways = (s.lateral_sigma + yaw_sigma * ds) ** 2 - s.lateral_sigma**2
                s.lateral_sigma += yaw_sigma * ds
                s.position_cov = s.position_cov + R @ np.diag([along, sideways, along]) @ R.T
                s.distance += ds
        s.pending_sum, s.pending_count = np.zeros(3), 0
        s.legs_t, s.legs_left, s.legs_right = t, left, right


def _append(pending: np.ndarray, rows: np.ndarray, last_t: float | None, name: str,
            limit: int | None) -> np.ndarray:
    if rows.shape[0] == 0:
        return pending
    if not np.all(np.isfinite(rows)):
        raise ValueError(f"{name} rows: every value must be a finite number")
    t = rows[:, 0]
    if np.any(np.diff(t) <= 0) or (last_t is not None and t[0] <= last_t):
        raise ValueError(f"{name} rows: times must increase (and follow the rows already given)")
    if limit is not None and pending.shape[0] + rows.shape[0] > limit:
        raise ValueError(f"{name} rows: more than {limit} waiting to be integrated; ask for a pose first")
    return np.concatenate([pending, rows]) if pending.shape[0] else rows


def _plain(value: Any) -> Any:
    return value.tolist() if isinstance(value, np.ndarray) else value


def _tilt_from_gravity(specific_force: np.ndarray, *, yaw: float) -> np.ndarray:
    """The rotation rover -> odometry frame with this heading whose up agrees with the accelerometer.

    At rest the accelerometer measures +g along the rover's up: f_rover = R^T (0, 0, g).
    Yaw, then pitch, then roll (intrinsic Z-Y-X).
    """
    f = specific_force / max(float(np.linalg.norm(specific_force)), 1e-9)
    pitch = float(np.arctan2(-f[0], np.hypot(f[1], f[2])))
    roll = float(np.arctan2(f[1], f[2]))
    return _exp(np.array([0.0, 0.0, yaw])) @ _exp(np.array([0.0, pitch, 0.0])) @ _exp(np.array([roll, 0.0, 0.0]))


def _blend(R: np.ndarray, target: np.ndarray, weight: float) -> np.ndarray:
    """R moved ``weight`` of the way toward ``target`` (on the rotation group)."""
    delta = cv2.Rodrigues(R.T @ target)[0].ravel()
    return R @ _exp(weight * delta)


def _exp(rotvec: np.ndarray) -> np.ndarray:
    """The rotation matrix of a rotation vector (OpenCV's Rodrigues: a tenth of scipy's cost here)."""
    return cv2.Rodrigues(np.asarray(rotvec, dtype=np.float64).reshape(3, 1))[0]
