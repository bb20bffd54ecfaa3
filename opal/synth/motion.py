"""The rover's walk: a dense true trajectory, frame times, and the leg and IMU logs it makes.

The gait of a six-legged tripod walker bobs the body: roll at the stride frequency (the two
tripods alternate sides), pitch and height at twice it. The legs slip, so the revolutions
logged are more than the ground walked; the gyro has a bias and noise, the accelerometer
sees gravity and noise.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.spatial.transform import Rotation

from vocab.frames import make_transform, rotation_rpy
from vocab.logs import ImuLog, OdometryLog
from opal.synth.config import SynthConfig
from opal.synth.terrain import Terrain

DT_S = 0.01  # dense time step of the true trajectory


@dataclass(frozen=True, slots=True, kw_only=True)
class Segment:
    """One part of the walk plan.

    kind: ``walk`` (amount in metres, bending by ``curvature_per_m``, positive to the left),
    ``turn`` on the spot (amount in radians, positive to the left), or ``stand`` (seconds).
    """

    kind: Literal["walk", "turn", "stand"]
    amount: float
    curvature_per_m: float = 0.0


@dataclass(frozen=True, slots=True, eq=False)
class Trajectory:
    """The true motion, sampled every DT_S.

    t_s, x_m, y_m, z_m, roll_rad, pitch_rad, yaw_rad: (N,) float64, scene frame.
    v_m_s, yaw_rate_rad_s: (N,) commanded forward speed and turn rate.
    frame_t_s: (F,) times at which frames are taken.
    """

    t_s: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    z_m: np.ndarray
    roll_rad: np.ndarray
    pitch_rad: np.ndarray
    yaw_rad: np.ndarray
    v_m_s: np.ndarray
    yaw_rate_rad_s: np.ndarray
    frame_t_s: np.ndarray

    def pose_at(self, t_s: float) -> np.ndarray:
        """Return T_scene_rover (4, 4) at time ``t_s`` (linear interpolation)."""
        values = [np.interp(t_s, self.t_s, a) for a in
                  (self.x_m, self.y_m, self.z_m, self.roll_rad, self.pitch_rad, self.yaw_rad)]
        x, y, z, roll, pitch, yaw = values
        return make_transform(rotation_rpy(roll, pitch, yaw), np.array([x, y, z]))


def plan_length_frames(plan: list[Segment], config: SynthConfig, *, video_rate: bool) -> int:
    """Return how many frames the plan fills at the configured frame interval."""
    duration = sum(_segment_duration(s, config) for s in plan)
    return int(np.floor(duration / frame_interval_s(config, video_rate=video_rate) + 1e-9)) + 1


def frame_interval_s(config: SynthConfig, *, video_rate: bool) -> float:
    """Seconds between frames: a photo every step_m walked, or video at video_fps."""
    return 1.0 / config.video_fps if video_rate else config.step_m / config.speed_m_s


def _turn_rate(config: SynthConfig) -> float:
    return config.turn_step_rad * config.speed_m_s / config.step_m


def _segment_duration(segment: Segment, config: SynthConfig) -> float:
    if segment.kind == "walk":
        return abs(segment.amount) / config.speed_m_s
    if segment.kind == "turn":
        return abs(segment.amount) / _turn_rate(config)
    return segment.amount


def make_trajectory(plan: list[Segment], n_frames: int, terrain: Terrain, config: SynthConfig,
                    rng: np.random.Generator, *, video_rate: bool = False) -> Trajectory:
    """Integrate the plan into a dense trajectory on the terrain, long enough for n_frames.

    The last segment is continued when the plan is shorter than ``n_frames``.
    """
    if n_frames < 1:
        raise ValueError(f"n_frames must be >= 1, got {n_frames}")
    interval = frame_interval_s(config, video_rate=video_rate)
    needed = (n_frames - 1) * interval
    plan = list(plan) or [Segment(kind="stand", amount=needed)]
    duration = sum(_segment_duration(s, config) for s in plan)
    if duration < needed:
        last = plan[-1]
        extra = needed - duration + interval
        amount = extra * (config.speed_m_s if last.kind == "walk" else
                          _turn_rate(config) if last.kind == "turn" else 1.0)
        plan.append(Segment(kind=last.kind, amount=np.copysign(amount, last.amount),
                            curvature_per_m=last.curvature_per_m))
    v_parts, w_parts = [np.zeros(int(round(config.stand_s / DT_S)))], [np.zeros(int(round(config.stand_s / DT_S)))]
    for segment in plan:
        n = max(int(round(_segment_duration(segment, config) / DT_S)), 1)
        if segment.kind == "walk":
            v = np.full(n, np.copysign(config.speed_m_s, segment.amount))
            w = v * segment.curvature_per_m
        elif segment.kind == "turn":
            v = np.zeros(n)
            w = np.full(n, np.copysign(_turn_rate(config), segment.amount))
        else:
            v = np.zeros(n)
            w = np.zeros(n)
        v_parts.append(v)
        w_parts.append(w)
    v = np.concatenate(v_parts + [np.zeros(int(1.0 / DT_S))])  # a second of standing at the end
    yaw_rate = np.concatenate(w_parts + [np.zeros(int(1.0 / DT_S))])
    # unintended heading drift while walking: slowly varying, of the configured rad per metre
    drift = gaussian_filter1d(rng.normal(0.0, 1.0, v.size), sigma=2.0 / DT_S, mode="wrap")
    drift = config.heading_drift_rad_per_m * config.speed_m_s * drift / max(drift.std(), 1e-12)
    yaw_rate = yaw_rate + np.where(v != 0, drift, 0.0)
    t = np.arange(v.size) * DT_S
    yaw = np.concatenate([[0.0], np.cumsum(yaw_rate[:-1] * DT_S)])
    x = np.concatenate([[0.0], np.cumsum(v[:-1] * np.cos(yaw[:-1]) * DT_S)])
    y = np.concatenate([[0.0], np.cumsum(v[:-1] * np.sin(yaw[:-1]) * DT_S)])
    # gait: the phase advances with the distance the legs travel
    leg_travel = np.abs(v) + np.abs(yaw_rate) * config.track_width_m / 2.0
    phase = rng.uniform(0, 2 * np.pi) + 2 * np.pi * np.concatenate([[0.0], np.cumsum(leg_travel[:-1] * DT_S)]) / config.stride_m
    wobble = 1.0 + 0.15 * np.sin(0.37 * phase + rng.uniform(0, 2 * np.pi))
    roll = config.bob_roll_rad * wobble * np.sin(phase)
    pitch = config.bob_pitch_rad * wobble * np.sin(2 * phase + 0.7)
    bob = config.bob_height_m * 0.5 * (1 - np.cos(2 * phase))
    # the ground under the feet: its tilt adds to the gait's
    half_length, half_width = 0.10, config.track_width_m / 2.0
    c, s = np.cos(yaw), np.sin(yaw)
    front = terrain.height_at(x + half_length * c, y + half_length * s)
    back = terrain.height_at(x - half_length * c, y - half_length * s)
    left = terrain.height_at(x - half_width * s, y + half_width * c)
    right = terrain.height_at(x + half_width * s, y - half_width * c)
    pitch = pitch + np.arctan2(back - front, 2 * half_length)
    roll = roll + np.arctan2(left - right, 2 * half_width)
    z = terrain.height_at(x, y) + bob
    frames = config.stand_s + interval * np.arange(n_frames)
    return Trajectory(t_s=t, x_m=x, y_m=y, z_m=z, roll_rad=roll, pitch_rad=pitch, yaw_rad=yaw,
                      v_m_s=v, yaw_rate_rad_s=yaw_rate, frame_t_s=frames)


def make_odometry(trajectory: Trajectory, config: SynthConfig, rng: np.random.Generator) -> OdometryLog:
    """Cumulative leg revolutions of each side, with slip (the legs turn more than the ground).

    A step's slip is common to both sides (``slip_mean``, ``slip_std``: the soil under the rover)
    plus each side's own part (``slip_side_std``), clipped to [0, ``slip_max``].
    """
    v, w = trajectory.v_m_s, trajectory.yaw_rate_rad_s
    ground_left = (v - w * config.track_width_m / 2.0) * DT_S
    ground_right = (v + w * config.track_width_m / 2.0) * DT_S
    # slip changes every step (half a second of walking), more when turning on the spot
    steps = int(np.ceil(v.size * DT_S / 0.5)) + 1
    common = rng.normal(config.slip_mean, config.slip_std, (steps, 1))
    slip = np.clip(common + rng.normal(0.0, config.slip_side_std, (steps, 2)), 0.0, config.slip_max)
    which = (np.arange(v.size) * DT_S / 0.5).astype(int)
    turning = (v == 0) & (w != 0)
    slip_left = np.clip(slip[which, 0] + 0.05 * turning, 0.0, 0.5)
    slip_right = np.clip(slip[which, 1] + 0.05 * turning, 0.0, 0.5)
    left = np.cumsum(ground_left / (config.stride_m * (1.0 - slip_left)))
    right = np.cumsum(ground_right / (config.stride_m * (1.0 - slip_right)))
    t_log = np.arange(0.0, trajectory.t_s[-1], 1.0 / config.odometry_rate_hz)
    return OdometryLog(t_s=t_log, left_rev=np.interp(t_log, trajectory.t_s, left),
                       right_rev=np.interp(t_log, trajectory.t_s, right))


def draw_gyro_bias(config: SynthConfig, rng: np.random.Generator) -> np.ndarray:
    """A clip's gyro bias (3,) rad/s, rover axes: normal with std ``gyro_bias_rad_s`` per axis, or
    uniform in +-``gyro_bias_rad_s`` (``gyro_bias_uniform``: every magnitude up to it as likely)."""
    if config.gyro_bias_uniform:
        return rng.uniform(-config.gyro_bias_rad_s, config.gyro_bias_rad_s, 3)
    return rng.normal(0.0, config.gyro_bias_rad_s, 3)


def make_imu(trajectory: Trajectory, config: SynthConfig, rng: np.random.Generator, *,
             bias_rad_s: np.ndarray | None = None) -> ImuLog:
    """Gyro (body rates + bias + noise) and accelerometer (specific force + noise), rover frame.

    ``bias_rad_s`` (3,): the clip's gyro bias; None draws it (:func:`draw_gyro_bias`).
    """
    rotations = Rotation.from_euler("ZYX", np.stack([trajectory.yaw_rad, trajectory.pitch_rad,
                                                     trajectory.roll_rad], axis=1))
    # body rate between dense samples: log of the relative rotation
    relative = rotations[:-1].inv() * rotations[1:]
    rates = relative.as_rotvec() / DT_S
    rates = np.vstack([rates, rates[-1:]])
    positions = np.stack([trajectory.x_m, trajectory.y_m, trajectory.z_m], axis=1)
    velocity = np.gradient(positions, DT_S, axis=0)
    acceleration = np.gradient(velocity, DT_S, axis=0)
    specific_world = acceleration + np.array([0.0, 0.0, config.gravity_m_s2])
    specific_body = rotations.inv().apply(specific_world)
    t_log = np.arange(0.0, trajectory.t_s[-1], 1.0 / config.imu_rate_hz)
    index = np.clip(np.searchsorted(trajectory.t_s, t_log), 0, trajectory.t_s.size - 1)
    bias = draw_gyro_bias(config, rng) if bias_rad_s is None else np.asarray(bias_rad_s, dtype=np.float64)
    gyro = rates[index] + bias + rng.normal(0.0, config.gyro_noise_rad_s, (t_log.size, 3))
    accel = specific_body[index] + rng.normal(0.0, config.accel_noise_m_s2, (t_log.size, 3))
    return ImuLog(t_s=t_log, gyro_rad_s=gyro, accel_m_s2=accel)


def on_log_clock(log: OdometryLog | ImuLog, config: SynthConfig) -> OdometryLog | ImuLog:
    """The log as its own clock stamps it: ``log_clock_offset_s`` behind the camera's
    (``opal run --log-offset-s`` adds it back)."""
    if config.log_clock_offset_s == 0.0:
        return log
    return dataclasses.replace(log, t_s=log.t_s - config.log_clock_offset_s)
