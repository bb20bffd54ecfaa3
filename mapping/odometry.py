"""Leg and IMU odometry: where the rover is at each frame, and how sure of it.

Distance from the legs: each side's tripod revolutions times the stride, less the expected slip;
the two sides' mean moves the rover along its own forward axis (turning on the spot moves them
in opposite directions: no distance). Attitude from the IMU by a complementary filter: the gyro,
less its bias, integrates the rotation; the accelerometer pulls pitch and roll slowly toward
gravity. A complementary filter rather than an EKF: the accelerometer's errors on a walking
rover are gait jerks, neither white nor modelled, and yaw is not observable from it at all, so
a filter with a time constant says what is known without a noise model the data cannot support.
The gyro bias is the mean rate while the legs stand still (before the walk, and at every stop).

Causal: the pose at time t uses only log rows up to t, as on the rover.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from mapping.config import OdometryConfig
from tracking.models import Pose


@dataclass(frozen=True, slots=True, kw_only=True)
class FramePose:
    """The pose at a frame and whether it had to be predicted (odometry gap: status 12)."""

    pose: Pose
    stale: bool
    distance_m: float  # walked since the start of the logs
    note: str = ""  # why it is stale, for the report


class Odometry:
    """Integrates the logs once; ``pose_at(t)`` returns the causal pose in the world frame.

    The world is the rover frame at ``t_world_s`` (the clip's first frame).

    Example:
        odometry = Odometry(clip.read_odometry(), clip.read_imu(), OdometryConfig(), t_world_s=t0)
        frame_pose = odometry.pose_at(t_s)
    """

    def __init__(self, legs, imu, config: OdometryConfig, *, t_world_s: float) -> None:
        self.config = config
        self._legs_t = np.asarray(legs.t_s, dtype=np.float64)
        self._legs_left = np.asarray(legs.left_rev, dtype=np.float64)
        self._legs_right = np.asarray(legs.right_rev, dtype=np.float64)
        if self._legs_t.size < 2 or np.asarray(imu.t_s).size < 2:
            raise ValueError("the odometry and IMU logs need at least two rows each")
        self._integrate_attitude(imu)
        self._integrate_position()
        T0 = self._transform_at(t_world_s)
        self._T_world_odo = np.linalg.inv(T0)
        self._world_pos_cov0 = self._pos_cov_at(t_world_s)
        self._yaw_var0 = self._yaw_var_at(t_world_s)

    # -- integration ---------------------------------------------------------------------------

    def _integrate_attitude(self, imu) -> None:
        c = self.config
        t = np.asarray(imu.t_s, dtype=np.float64)
        gyro = np.asarray(imu.gyro_rad_s, dtype=np.float64)
        accel = np.asarray(imu.accel_m_s2, dtype=np.float64)
        # standing: neither side's legs move (turning on the spot moves both, oppositely)
        left_rate = np.gradient(self._legs_left, self._legs_t)
        right_rate = np.gradient(self._legs_right, self._legs_t)
        standing_at_legs = np.maximum(np.abs(left_rate), np.abs(right_rate)) < c.standing_rev_per_s
        standing = np.interp(t, self._legs_t, standing_at_legs.astype(float)) > 0.99
        # the bias is known from the standing samples seen so far (causal running mean)
        count = np.cumsum(standing)
        total = np.cumsum(np.where(standing[:, None], gyro, 0.0), axis=0)
        bias = np.where(count[:, None] > 0, total / np.maximum(count, 1)[:, None], 0.0)
        n = t.size
        rotations = np.empty((n, 3, 3))
        # the first attitude: level it on the accelerometer (pitch, roll), heading 0
        R = _tilt_from_gravity(accel[0], yaw=0.0)
        alpha_per_s = 1.0 / c.tilt_time_constant_s
        yaw_var = np.zeros(n)
        turned = walk = 0.0
        for k in range(n):
            if k > 0:
                dt = t[k] - t[k - 1]
                omega = gyro[k] - bias[k]
                R = R @ Rotation.from_rotvec(omega * dt).as_matrix()
                turned += abs(omega[2]) * dt
                # tilt correction: rotate toward the measured gravity, keeping the heading
                yaw = np.arctan2(R[1, 0], R[0, 0])
                target = _tilt_from_gravity(accel[k], yaw=yaw)
                R = _blend(R, target, min(1.0, alpha_per_s * dt))
                # heading variance: the bias estimate's error over the elapsed time, the noise's
                # random walk, and the gyro's scale error over the angle turned
                bias_sigma = c.gyro_noise_rad_s / np.sqrt(max(count[k], 1))
                walk += (c.gyro_noise_rad_s * dt) ** 2
                yaw_var[k] = (bias_sigma * (t[k] - t[0])) ** 2 + walk + (c.turn_scale_sigma * turned) ** 2
            rotations[k] = R
        self._imu_t = t
        self._rotations = rotations
        self._yaw_var = yaw_var

    def _integrate_position(self) -> None:
        c = self.config
        mean = 0.5 * (self._legs_left + self._legs_right)
        step = np.diff(mean, prepend=mean[:1]) * c.stride_m * (1.0 - c.slip)
        positions = np.zeros((self._legs_t.size, 3))
        covariances = np.zeros((self._legs_t.size, 3, 3))
        distance = np.cumsum(np.abs(step))
        p = np.zeros(3)
        P = np.zeros((3, 3))
        lateral_sigma = 0.0
        for k in range(self._legs_t.size):
            if k > 0 and step[k] != 0.0:
                R = self._rotation_at(self._legs_t[k])
                p = p + R[:, 0] * step[k]
                ds = abs(step[k])
                # slip is correlated over a stride: along-track variance grows with distance; a
                # heading error is a bias: the sideways error grows with distance times it
                yaw_sigma = np.sqrt(self._yaw_var_at(self._legs_t[k]))
                along = c.slip_sigma**2 * ds * c.stride_m
                sideways = (lateral_sigma + yaw_sigma * ds) ** 2 - lateral_sigma**2
                lateral_sigma += yaw_sigma * ds
                P = P + R @ np.diag([along, sideways, along]) @ R.T
            positions[k], covariances[k] = p, P
        self._positions, self._pos_cov, self._distance = positions, covariances, distance

    # -- queries -------------------------------------------------------------------------------

    def _rotation_at(self, t_s: float) -> np.ndarray:
        k = int(np.clip(np.searchsorted(self._imu_t, t_s, side="right") - 1, 0, self._imu_t.size - 1))
        return self._rotations[k]

    def _yaw_var_at(self, t_s: float) -> float:
        k = int(np.clip(np.searchsorted(self._imu_t, t_s, side="right") - 1, 0, self._imu_t.size - 1))
        return float(self._yaw_var[k])

    def _leg_index(self, t_s: float) -> int:
        return int(np.clip(np.searchsorted(self._legs_t, t_s, side="right") - 1, 0, self._legs_t.size - 1))

    def _pos_cov_at(self, t_s: float) -> np.ndarray:
        return self._pos_cov[self._leg_index(t_s)]

    def _transform_at(self, t_s: float) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = self._rotation_at(t_s)
        T[:3, 3] = self._positions[self._leg_index(t_s)]
        return T

    def pose_at(self, t_s: float) -> FramePose:
        """The world pose at ``t_s`` from the rows up to ``t_s``; stale when the legs' last row is
        older than ``max_gap_s`` (the pose then holds the last position: predicted)."""
        k = self._leg_index(t_s)
        stale = bool(t_s - self._legs_t[k] > self.config.max_gap_s)
        T = self._T_world_odo @ self._transform_at(t_s)
        R0 = self._T_world_odo[:3, :3]
        cov = R0 @ (self._pos_cov_at(t_s) - self._world_pos_cov0) @ R0.T
        cov = 0.5 * (cov + cov.T) + np.eye(3) * 1e-8
        yaw_var = max(self._yaw_var_at(t_s) - self._yaw_var0, 0.0)
        if stale:  # unknown motion since the last row: a stride of doubt a second
            gap = t_s - self._legs_t[k]
            cov = cov + np.eye(3) * (self.config.stride_m * gap) ** 2
        return FramePose(pose=Pose(T_world_rover=T, position_covariance_m2=cov, yaw_variance_rad2=yaw_var),
                         stale=stale, distance_m=float(self._distance[k]))


def _tilt_from_gravity(specific_force: np.ndarray, *, yaw: float) -> np.ndarray:
    """The rotation rover -> odometry frame with this heading whose up agrees with the accelerometer.

    At rest the accelerometer measures +g along the rover's up: f_rover = R^T (0, 0, g).
    """
    f = specific_force / max(float(np.linalg.norm(specific_force)), 1e-9)
    pitch = float(np.arctan2(-f[0], np.hypot(f[1], f[2])))
    roll = float(np.arctan2(f[1], f[2]))
    return Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()


def _blend(R: np.ndarray, target: np.ndarray, weight: float) -> np.ndarray:
    """R moved ``weight`` of the way toward ``target`` (on the rotation group)."""
    delta = Rotation.from_matrix(R.T @ target).as_rotvec()
    return R @ Rotation.from_rotvec(weight * delta).as_matrix()
