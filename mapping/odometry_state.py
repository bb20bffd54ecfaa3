"""What the odometry filter remembers, as a checkpointable state (JSON-ready and back, checked)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vocab.pose import Pose

# the error state: attitude (3), position (3), gyro bias (3), the legs' turn scale k, the last frame's heading
N_ERROR = 11


@dataclass(frozen=True, slots=True, kw_only=True)
class FramePose:
    """The pose at a frame and whether it had to be predicted (odometry gap: status 12)."""

    pose: Pose
    stale: bool
    distance_m: float  # walked since the start of the logs
    note: str = ""  # why it is stale, for the report

    @property
    def heading_sigma_rad(self) -> float:
        """The heading's standard deviation, radians."""
        return math.sqrt(self.pose.yaw_variance_rad2)


@dataclass(slots=True)
class OdometryState:
    """Everything the filter remembers, and the rows not integrated yet.

    Everything the filter remembers: the same size whatever the length of the walk, plus the
    rows added but not integrated yet (newer than the last pose asked for).
    """

    imu_t: float | None = None  # the last IMU reading integrated
    R: np.ndarray = field(default_factory=lambda: np.eye(3))  # rover -> odometry frame
    position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    bias: np.ndarray = field(default_factory=lambda: np.zeros(3))  # gyro bias, rad/s, rover axes
    turn_scale: float = 0.0  # k: the legs' differential reads a turn (1 + k) times
    P: np.ndarray = field(default_factory=lambda: np.zeros((N_ERROR, N_ERROR)))  # error-state covariance
    pending_sum: np.ndarray = field(default_factory=lambda: np.zeros(3))  # gyro since the last legs row
    pending_up_sum: np.ndarray = field(default_factory=lambda: np.zeros(3))  # R^T e_z at those readings
    pending_vertical: float = 0.0  # their sum of e_z . R gyro: the gyro's rate about the vertical
    pending_count: int = 0
    gravity_sum: np.ndarray = field(default_factory=lambda: np.zeros(2))  # measured up's x, y since gravity_t
    gravity_count: int = 0
    gravity_t: float | None = None  # the start of the accelerometer's window
    legs_t: float | None = None  # the last legs row integrated
    legs_left: float = 0.0
    legs_right: float = 0.0
    forward: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0]))  # R's x at the last legs row
    distance: float = 0.0
    gated_count: int = (
        0  # updates over the chi-square gate, down-weighted (slip, jolts); jolted accelerometer readings left out
    )
    T_world_odo: np.ndarray | None = None  # fixed by the first pose asked for after the first IMU row
    frame_t: float | None = None  # the last pose asked for
    clone_t: float | None = None  # the frame before it, whose attitude is cloned (a turn seen since it)
    clone_R: np.ndarray | None = None  # that frame's attitude, rover -> odometry frame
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
            if name in _OPTIONAL and value is None:
                values[name] = None
            elif isinstance(default, np.ndarray) or name in ("T_world_odo", "clone_R"):
                try:
                    array = np.array(value, dtype=np.float64)
                except (TypeError, ValueError):
                    raise ValueError(f"odometry state {name}: must be an array of numbers") from None
                shape = {"T_world_odo": (4, 4), "clone_R": (3, 3)}.get(name, getattr(default, "shape", None))
                if name.endswith("_rows") and array.size == 0:
                    array = array.reshape(default.shape)
                if name.endswith("_rows") and array.ndim == 2 and array.shape[1] == default.shape[1]:
                    shape = array.shape  # any number of rows
                if array.shape != shape or not np.all(np.isfinite(array)):
                    raise ValueError(f"odometry state {name}: must be {shape} finite numbers")
                values[name] = array
            elif isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value):
                values[name] = int(value) if name.endswith("count") else float(value)
            else:
                raise ValueError(f"odometry state {name}: must be a finite number, got {value!r}")
        return OdometryState(**values)


_OPTIONAL = ("imu_t", "legs_t", "gravity_t", "T_world_odo", "frame_t", "clone_t", "clone_R")


def _plain(value: Any) -> Any:
    return value.tolist() if isinstance(value, np.ndarray) else value


def append_rows(
    pending: np.ndarray, rows: np.ndarray, last_t: float | None, name: str, limit: int | None
) -> np.ndarray:
    """``pending`` with ``rows`` (t first) appended, checked: finite, in time order, within ``limit``."""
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
