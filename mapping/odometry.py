"""Leg and IMU odometry: where the rover is at each frame, and how sure of it.

An error-state Kalman filter (Sola, "Quaternion kinematics for the error-state Kalman filter",
2017, sections 5 and 7, with a world-frame attitude error). The nominal state is the attitude R
(rover -> odometry frame: gravity-aligned, heading 0 at the first IMU reading), the position, the
gyro's bias on all three axes and k, the scale error of the legs' turn reading; the error state
is (dpsi_0: the previous frame's heading error, cloned at each frame; Roumeliotis and Burdick 2002)

    dx = [dtheta (3, world-frame rotation), dp (3), db (3), dk (1), dpsi_0 (1)]    P: (11, 11)

- Predict, at each IMU reading: R <- R Exp((gyro - b) dt); the attitude error grows with the
  gyro's noise and, through -R dt, with the bias' error.
- The legs move the rover along its own forward axis by the two sides' mean revolutions times the
  stride times (1 - slip); their doubt grows along the track, and a heading error turns into a
  sideways error through the state's correlation.
- The legs' differential, (right - left) revolutions x stride x (1 - slip) / track width over a
  leg row's interval, is a measurement of the yaw rate, (1 + k) (gyro_z - b_z): the legs see yaw
  without the gyro's bias, the gyro sees it without the legs' slip. Chi-square gated: one side
  slipping alone barely counts.
- The accelerometer's direction is a measurement of the up axis in the rover frame (pitch and
  roll; yaw is not observable from it), gated against the gait's jolts.
- When neither side's legs move, the gyro's mean over the interval is a measurement of its bias
  (zero-rate update). Turning on the spot moves both sides, oppositely: not standing.
- The camera's turn since the previous frame (``opal.visual_turn``, :meth:`Odometry.observe_turn`)
  measures the heading's change, dpsi - dpsi_0, without the legs' slip or the gyro's bias.

The world is the rover frame at the first frame (DESIGN.md): when it is fixed, the position and
heading errors are re-referenced to it (their rows and columns of P zeroed: they are exactly known
there, by definition), so the reported covariance is the doubt grown since the first frame.

Incremental and causal, as on the rover: rows are added as they arrive (a whole log at once for a
recorded clip, a few rows per request for ``opal serve``); ``pose_at(t)`` integrates the rows up
to ``t`` in time order and then drops them, so the state does not grow with the walk (only the
rows not yet integrated are kept, capped for a streaming source). The same rows give the same
poses however they are split into calls.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from mapping.config import OdometryConfig
from mapping.odometry_state import N_ERROR, FramePose, OdometryState, append_rows
from mapping.rotations import cross_matrix, exp_rotation, log_rotation, tilt_from_gravity
from vocab.chi2 import chi2_quantile
from vocab.pose import Pose

NO_ODOMETRY = "no odometry: tracking in the rover frame, the pose held at the start"
MAX_PENDING_ROWS = 100_000  # rows added but not yet integrated (about half an hour of IMU at 50 Hz)
# a window's end on a reading's time: a log's times round differently through a bag or an offset
# (1e-15 s), and a window of 70 readings of 0.02 s ending on one must end there either way
TIME_TOLERANCE_S = 1e-6

# error-state indices
TH, POS, BIAS, K, CLONE = slice(0, 3), slice(3, 6), slice(6, 9), 9, 10
YAW = 2  # dtheta's z: the heading error about the odometry frame's vertical
_E_Z_CROSS = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])  # [e_z]x
_EYE3 = np.eye(3)
for _constant in (_E_Z_CROSS, _EYE3):
    _constant.setflags(write=False)


class Odometry:
    """Integrates leg and IMU rows as they come; ``pose_at(t)`` returns the causal world pose.

    The world is the odometry frame at the first ``pose_at`` (the first frame): the rover there.
    ``log_offset_s`` is added to every row's time: the logs' clock on the camera's.

    Example:
        odometry = Odometry(OdometryConfig())
        odometry.add_legs(t_s, left_rev, right_rev); odometry.add_imu(t_s, gyro, accel)
        frame_pose = odometry.pose_at(t_s)
    """

    def __init__(
        self,
        config: OdometryConfig,
        state: OdometryState | None = None,
        *,
        max_pending_rows: int | None = MAX_PENDING_ROWS,
        log_offset_s: float = 0.0,
    ) -> None:
        if not math.isfinite(log_offset_s):
            raise ValueError(f"log_offset_s must be a finite number, got {log_offset_s}")
        self.config = config
        self.max_pending_rows = max_pending_rows  # None: no cap (a recorded log, added whole)
        self.log_offset_s = float(log_offset_s)
        self.state = state if state is not None else OdometryState()
        self._gate1 = chi2_quantile(config.gate_probability, 1)
        self._gate2 = chi2_quantile(config.gate_probability, 2)
        self._gate3 = chi2_quantile(config.gate_probability, 3)

    @staticmethod
    def from_logs(legs, imu, config: OdometryConfig, *, t_world_s: float, log_offset_s: float = 0.0) -> Odometry:
        """An odometry holding whole logs, its world fixed at ``t_world_s`` (a clip's first frame).

        Raises:
            ValueError: When a log has fewer than two rows.
        """
        if np.asarray(legs.t_s).size < 2 or np.asarray(imu.t_s).size < 2:
            raise ValueError("the odometry and IMU logs need at least two rows each")
        odometry = Odometry(config, max_pending_rows=None, log_offset_s=log_offset_s)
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
        rows = np.column_stack(
            [
                np.asarray(t_s, dtype=np.float64).ravel() + self.log_offset_s,
                np.asarray(left_rev, dtype=np.float64).ravel(),
                np.asarray(right_rev, dtype=np.float64).ravel(),
            ]
        )
        s = self.state
        s.legs_rows = append_rows(
            s.legs_rows, rows, s.legs_rows[-1, 0] if len(s.legs_rows) else s.legs_t, "odometry", self.max_pending_rows
        )

    def add_imu(self, t_s, gyro_rad_s, accel_m_s2) -> None:
        """Append IMU rows (gyro rad/s and accelerometer m/s², rover frame; (N, 3) each).

        Raises:
            ValueError: As :meth:`add_legs`.
        """
        t = np.asarray(t_s, dtype=np.float64).reshape(-1, 1) + self.log_offset_s
        gyro = np.asarray(gyro_rad_s, dtype=np.float64).reshape(-1, 3)
        accel = np.asarray(accel_m_s2, dtype=np.float64).reshape(-1, 3)
        if not t.shape[0] == gyro.shape[0] == accel.shape[0]:
            raise ValueError(f"imu rows: {t.shape[0]} times, {gyro.shape[0]} gyro, {accel.shape[0]} accel")
        s = self.state
        s.imu_rows = append_rows(
            s.imu_rows,
            np.hstack([t, gyro, accel]),
            s.imu_rows[-1, 0] if len(s.imu_rows) else s.imu_t,
            "imu",
            self.max_pending_rows,
        )

    def continue_from(self, saved: OdometryState) -> None:
        """Take up a checkpointed state saved without its rows (``opal run --resume``), keeping the rows after it.

        This odometry holds the whole logs (:meth:`from_logs`); the rows the saved state had
        integrated are dropped, the rest wait as they would have.
        """
        legs, imu = self.state.legs_rows, self.state.imu_rows
        if saved.legs_t is not None:
            legs = legs[legs[:, 0] > saved.legs_t]
        if saved.imu_t is not None:
            imu = imu[imu[:, 0] > saved.imu_t]
        self.state = dataclasses.replace(saved, legs_rows=legs, imu_rows=imu)

    # -- output --------------------------------------------------------------------------------

    def pose_at(self, t_s: float) -> FramePose:
        """The world pose at ``t_s`` from the rows up to ``t_s``.

        The world pose at ``t_s`` from the rows up to ``t_s``; stale when a log's last row is
        older than ``max_gap_s`` (the pose then holds the last position, its doubt growing).

        Times must not go back: rows up to ``t_s`` are integrated and dropped.
        """
        s, c = self.state, self.config
        latest = max((v for v in (s.imu_t, s.legs_t) if v is not None), default=None)
        if latest is not None and t_s < latest:
            raise ValueError(f"pose asked at {t_s:.3f} s, but rows up to {latest:.3f} s are integrated")
        if s.frame_t is not None and t_s > s.frame_t and s.imu_t is not None:
            self._clone_heading()  # a new frame: the last one's heading kept, for a turn seen since
        s.frame_t = float(t_s)
        self._integrate_until(t_s)
        if s.imu_t is None:  # nothing yet: the start, held
            note = NO_ODOMETRY if s.legs_t is None else f"no IMU rows up to {t_s:.2f} s: the pose is held"
            return FramePose(pose=Pose(T_world_rover=np.eye(4)), stale=True, distance_m=float(s.distance), note=note)
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = s.R, s.position
        if s.T_world_odo is None:
            s.T_world_odo = np.linalg.inv(T)
            # the world is the rover here: its position and heading are exactly known in it
            for index in (*range(POS.start, POS.stop), YAW):
                s.P[index, :] = 0.0
                s.P[:, index] = 0.0
        R0 = s.T_world_odo[:3, :3]
        cov = R0 @ s.P[POS, POS] @ R0.T
        cov = 0.5 * (cov + cov.T) + np.eye(3) * 1e-8
        yaw_var = max(float(s.P[YAW, YAW]), 0.0)
        notes = []
        for name, last in (("odometry", s.legs_t), ("imu", s.imu_t)):
            gap = math.inf if last is None else t_s - last
            if gap > c.max_gap_s:
                notes.append(f"no {name} rows yet" if last is None else f"{name} {gap:.2f} s old")
                if name == "odometry" and last is not None:  # unknown motion: a stride of doubt a second
                    cov = cov + np.eye(3) * (c.stride_m * gap) ** 2
        note = "; ".join(notes) + ": the pose is predicted" if notes else ""
        return FramePose(
            pose=Pose(T_world_rover=s.T_world_odo @ T, position_covariance_m2=cov, yaw_variance_rad2=yaw_var),
            stale=bool(notes),
            distance_m=float(s.distance),
            note=note,
        )

    def observe_turn(self, from_t_s: float, rotation_rad: np.ndarray, covariance_rad2: np.ndarray) -> bool:
        """Update on the turn seen from the frame at ``from_t_s`` to the last pose asked for.

        ``rotation_rad`` (3,): R_prev^T R_now's rotation vector, rover axes, and its (3, 3)
        covariance (``opal.visual_turn``). y = R^T e_z . log((R_0^T R)^T R_seen), H = dpsi - dpsi_0;
        gated as the others. False when not used: no frame cloned at ``from_t_s`` (the first, a skip).
        """
        s = self.state
        if s.clone_R is None or s.clone_t is None or abs(s.clone_t - float(from_t_s)) > TIME_TOLERANCE_S:
            return False
        rotation = np.asarray(rotation_rad, dtype=np.float64).reshape(3)
        covariance = np.asarray(covariance_rad2, dtype=np.float64).reshape(3, 3)
        if not (np.all(np.isfinite(rotation)) and np.all(np.isfinite(covariance))):
            return False
        up = s.R[2, :]  # the vertical in the rover's axes now
        believed = s.clone_R.T @ s.R
        y = float(up @ log_rotation(believed.T @ exp_rotation(rotation)))
        H = np.zeros((1, N_ERROR))
        H[0, YAW], H[0, CLONE] = 1.0, -1.0
        R = np.array([[max(float(up @ covariance @ up), 1e-12)]])
        self._update(np.array([y]), H, slice(0, N_ERROR), R, self._gate1)
        s.clone_R, s.clone_t = None, None  # used once
        return True

    def _clone_heading(self) -> None:
        """Keep the last frame's attitude and its heading's error as the clone state."""
        s = self.state
        s.clone_R, s.clone_t = s.R.copy(), s.frame_t
        P = s.P
        P[CLONE, :] = P[YAW, :]
        P[:, CLONE] = P[:, YAW]
        P[CLONE, CLONE] = P[YAW, YAW]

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
            s.imu_t = t
            s.R = tilt_from_gravity(accel, yaw=0.0)
            s.forward = s.R[:, 0].copy()
            s.P = np.zeros((N_ERROR, N_ERROR))
            s.P[0, 0] = s.P[1, 1] = c.gravity_tilt_sigma_rad**2
            s.P[BIAS, BIAS] = np.eye(3) * c.gyro_bias_sigma_rad_s**2
            s.P[K, K] = c.legs_turn_scale_sigma**2
            return
        dt = t - s.imu_t
        s.imu_t = t
        self._predict(gyro, dt)
        self._update_gravity(accel, dt)
        # standing or not is known when the legs row closing this interval comes
        up = s.R[2, :]
        s.pending_sum = s.pending_sum + gyro
        s.pending_up_sum = s.pending_up_sum + up
        s.pending_vertical += float(up @ gyro)
        s.pending_count += 1

    def _predict(self, gyro: np.ndarray, dt: float) -> None:
        """Sola (2017) 7.2 with a global attitude error: dtheta' = dtheta - R db dt + noise."""
        s, c = self.state, self.config
        omega = gyro - s.bias
        R = s.R
        s.R = R @ exp_rotation(omega * dt)
        P = s.P
        A = -R * dt  # d dtheta / d db
        P[TH, :] += A @ P[BIAS, :]
        P[:, TH] += P[:, BIAS] @ A.T
        # gyro noise over the reading; its scale error over the angle turned (taken as correlated
        # over a radian: heading variance turn_scale_sigma^2 per radian turned)
        turned = abs(float((R @ omega)[2])) * dt
        P[TH, TH] += _EYE3 * (c.gyro_noise_rad_s * dt) ** 2
        P[YAW, YAW] += c.turn_scale_sigma**2 * turned
        P[BIAS, BIAS] += _EYE3 * (c.gyro_bias_walk_rad_s_per_sqrt_s**2 * dt)
        # k: first-order Gauss-Markov, spread legs_turn_scale_sigma, time constant legs_turn_scale_time_s
        phi = math.exp(-dt / c.legs_turn_scale_time_s)
        s.turn_scale *= phi
        P[K, :] *= phi
        P[:, K] *= phi
        P[K, K] += c.legs_turn_scale_sigma**2 * (1.0 - phi * phi)

    def _update_gravity(self, accel: np.ndarray, dt: float) -> None:
        """The accelerometer's direction measures the up axis: R f / |f| = e_z + [e_z]x dtheta.

        Its error on a walking rover is the gait's accelerations over gravity, not white: they
        repeat with the stride, so the readings of ``gravity_correlation_s`` are one measurement
        of ``gravity_tilt_sigma_rad``: their mean (turned into the odometry frame reading by
        reading, so the gait's own roll and pitch cancel) updates the filter once a window. A
        reading further from the predicted up than its share of that doubt allows (a jolt: a
        step's impact, a stop) is left out of the mean.
        """
        s, c = self.state, self.config
        norm = float(np.linalg.norm(accel))
        if not norm > 0:
            return
        up = s.R @ accel / norm  # the measured up, odometry frame
        share = c.gravity_correlation_s / dt if dt > 0 else 1.0  # readings in one correlation time
        if float(up[0] ** 2 + up[1] ** 2) > self._gate2 * c.gravity_tilt_sigma_rad**2 * max(share, 1.0):
            s.gated_count += 1
        else:
            s.gravity_sum = s.gravity_sum + up[:2]
            s.gravity_count += 1
        if s.gravity_t is None:
            s.gravity_t = s.imu_t - dt
        if s.imu_t - s.gravity_t >= c.gravity_correlation_s - TIME_TOLERANCE_S:
            if s.gravity_count:
                R = np.eye(2) * c.gravity_tilt_sigma_rad**2
                self._update(s.gravity_sum / s.gravity_count, _E_Z_CROSS[:2], TH, R, self._gate2)
            s.gravity_sum, s.gravity_count, s.gravity_t = np.zeros(2), 0, s.imu_t

    def _legs_row(self, row: np.ndarray) -> None:
        s, c = self.state, self.config
        t, left, right = (float(v) for v in row)
        if s.legs_t is not None and t > s.legs_t:
            dt = t - s.legs_t
            d_left, d_right = left - s.legs_left, right - s.legs_right
            n = s.pending_count
            gyro_mean = s.pending_sum / n if n else None
            # standing: neither side's legs move (turning on the spot moves both, oppositely)
            moved = max(abs(d_left), abs(d_right))
            if moved < c.standing_rev_per_s * dt or moved == 0.0:
                if gyro_mean is not None and s.imu_t is not None:
                    R = np.eye(3) * (c.gyro_noise_rad_s**2 / n)
                    self._update(gyro_mean - s.bias, np.eye(3), BIAS, R, self._gate3)
            else:
                ground = c.stride_m * (1.0 - c.slip)
                step_left, step_right = d_left * ground, d_right * ground
                self._walk(0.5 * (step_left + step_right))
                if gyro_mean is not None and s.imu_t is not None:
                    travel = 0.5 * (abs(step_left) + abs(step_right))
                    self._update_legs_yaw(
                        (step_right - step_left) / c.track_width_m / dt, travel, dt, on_spot=step_left * step_right < 0
                    )
        s.pending_sum, s.pending_up_sum, s.pending_vertical, s.pending_count = np.zeros(3), np.zeros(3), 0.0, 0
        s.legs_t, s.legs_left, s.legs_right = t, left, right
        s.forward = s.R[:, 0].copy()

    def _walk(self, step: float) -> None:
        """Move along the rover's forward axis (its mean over the interval); dp' = dp - [v]x dtheta."""
        s, c = self.state, self.config
        if step == 0.0:
            return
        forward = s.forward + s.R[:, 0]
        v = forward / np.linalg.norm(forward) * step
        s.position = s.position + v
        P = s.P
        A = -cross_matrix(v)  # d dp / d dtheta
        P[POS, :] += A @ P[TH, :]
        P[:, POS] += P[:, TH] @ A.T
        # slip is correlated over a stride: along-track (and up the slope) variance grows with distance
        along = c.slip_sigma**2 * abs(step) * c.stride_m
        R = s.R
        P[POS, POS] += R @ np.diag([along, 0.0, along]) @ R.T
        s.distance += abs(step)

    def _update_legs_yaw(self, rate: float, travel: float, dt: float, *, on_spot: bool) -> None:
        """Update on the legs' yaw rate, a measurement of e_z . R (gyro - b).

        The legs' yaw rate measures e_z . R (gyro - b), the turn about the vertical; (1 + k)
        times it when turning on the spot (the two sides' legs moving oppositely scuff).

        k is only for turns on the spot: on a curve of constant radius a scale error and the
        bias are one unknown, and the filter would wander along it; there the slip's spread is
        in the noise.

        The vertical, not the rover's own z: the gait's roll and pitch make the gyro's z read
        -pitch_rate sin(roll) besides the turn, which the legs do not see (a regression of the
        legs on it would find k < 0 and a bias that is none).
        """
        s, c = self.state, self.config
        readings = s.pending_count
        up = s.pending_up_sum / readings  # mean R^T e_z over the interval
        omega_z = float(s.pending_vertical / readings - up @ s.bias)
        scale = 1.0 + s.turn_scale if on_spot else 1.0
        predicted = scale * omega_z
        H = np.zeros((1, N_ERROR))
        H[0, BIAS] = -scale * up
        H[0, K] = omega_z if on_spot else 0.0
        # the legs' random walk over this interval's travel; the slip's spread scaling the turn
        # read (correlated over a stride, as along the track: slip_sigma^2 (rate dt)^2 stride / travel);
        # and the gyro readings' noise
        R = (
            c.legs_yaw_noise_rad_per_sqrt_m**2 * travel / dt**2
            + c.slip_sigma**2 * rate**2 * c.stride_m / travel
            + scale**2 * c.gyro_noise_rad_s**2 / readings
        )
        self._update(np.array([rate - predicted]), H, slice(0, N_ERROR), np.array([[R]]), self._gate1)

    def _update(self, y: np.ndarray, H: np.ndarray, columns: slice, R: np.ndarray, gate: float) -> bool:
        """Kalman update of the error state, injected into the nominal state.

        Kalman update of the error state on innovation y (m,), H (m, columns), noise R (m, m);
        inject the correction into the nominal state.

        Over the chi-square gate the measurement is not thrown away but taken as that much less
        sure: its innovation covariance S is scaled by NIS / gate, so its NIS is the gate's and its
        pull 1 / (NIS / gate) of a full one (a side slipping alone: a hundredth). Throwing such
        updates away biased the bias wherever the legs were noisier than modelled, since the
        ones refused lay on one side of a wrong estimate. False when it was over the gate.
        """
        s = self.state
        P = s.P
        PHt = P[:, columns] @ H.T  # (10, m)
        S = H @ PHt[columns] + R
        S_inv = 1.0 / S if S.shape == (1, 1) else np.linalg.inv(S)
        nis = float(y @ S_inv @ y)
        inside = nis <= gate
        if not inside:
            s.gated_count += 1
            S_inv = S_inv * (gate / nis)
        K_gain = PHt @ S_inv
        dx = K_gain @ y
        s.P = P - K_gain @ PHt.T
        s.P = 0.5 * (s.P + s.P.T)
        # inject: R_true = Exp(dtheta) R (world-frame error)
        s.R = exp_rotation(dx[TH]) @ s.R
        s.position = s.position + dx[POS]
        s.bias = s.bias + dx[BIAS]
        s.turn_scale += float(dx[K])
        if s.clone_R is not None:  # the clone's heading error is about the vertical, as dtheta's z
            s.clone_R = exp_rotation(np.array([0.0, 0.0, float(dx[CLONE])])) @ s.clone_R
        return inside
