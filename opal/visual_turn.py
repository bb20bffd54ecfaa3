"""How far the rover turned between two frames, as its left camera saw it.

The legs read a turn through their two sides' slips and the gyro through its bias, and both
wander (benchmarks/RESULTS.md, "Odometry without a standstill"). The ground and the rocks stay
where they are, so the rotation between two photos of them is a heading measurement that
neither wanders with the walk nor drifts with time; the odometry takes it as a measurement of
its heading's change between the two frames (``mapping.odometry.Odometry.observe_turn``).

A frame-to-frame stereo visual odometry (Nistér, Naroditsky and Bergen, "Visual odometry",
2004; Geiger's libviso2 the same way) from OpenCV's parts:

1. corners of the previous frame's rectified left image where it has a trusted disparity
   (``cv2.goodFeaturesToTrack``), made 3-D by that disparity;
2. tracked into this frame by pyramidal Lucas-Kanade (``cv2.calcOpticalFlowPyrLK``), each
   started where the odometry's motion over the interval puts it, and kept only when tracking
   it back lands where it started;
3. the camera's motion from those 3-D points to their new pixels (``cv2.solvePnPRansac``, then
   ``cv2.solvePnPRefineLM`` on the inliers);
4. the rotation's covariance, sigma^2 (J^T J)^-1 of the inliers' reprojection (J from
   ``cv2.projectPoints``), sigma from their own residuals: a blurred, noisy or badly tracked
   frame says so by itself.

Too few inliers (a smooth scene, a blinded camera, the first frame): no measurement, and the
odometry goes on with the legs and the gyro alone.
"""

from __future__ import annotations

import base64
from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
import numpy as np

from opal.cloud import StereoGeometry, reproject_points
from opal.config import VisualTurnConfig

if TYPE_CHECKING:
    from opal.detector import DetectionResult


@dataclass(frozen=True, slots=True)
class SeenTurn:
    """The rover's rotation from the previous frame to this one, as the camera saw it.

    rotation_rad: (3,) rotation vector of R_prev^T R_now (rover axes of the previous frame).
    covariance_rad2: (3, 3) its covariance. inliers: corners that agree with it.
    from_t_s: the previous frame's time (the measurement is between it and this frame).
    """

    rotation_rad: np.ndarray
    covariance_rad2: np.ndarray
    inliers: int
    from_t_s: float


@dataclass(frozen=True, slots=True)
class _Previous:
    t_s: float
    image: np.ndarray  # rectified left, the camera's own grey
    corners_px: np.ndarray  # (N, 1, 2) float32
    points_m: np.ndarray  # (N, 3) float64, the previous rectified left camera's frame


class VisualTurn:
    """Remembers the previous frame and measures the turn from it to each new one.

    Example:
        turns = VisualTurn(detector.geometry, config.visual_turn)
        seen = turns.measure_frame(t_s, detector.detect(left, right), T_world_rover)  # None at first
    """

    def __init__(
        self,
        geometry: StereoGeometry,
        config: VisualTurnConfig,
        *,
        min_confidence: float = 0.5,
    ) -> None:
        self.config = config
        self.min_confidence = min_confidence  # a disparity's WLS confidence under this: a depth edge, untrusted
        g = self.geometry = geometry  # the rectified left camera's, T_rover_camera rover <- it
        self.K = np.array([[g.focal_px, 0.0, g.cx_px], [0.0, g.focal_px, g.cy_px], [0.0, 0.0, 1.0]])
        self.T_rover_rect = g.T_rover_camera
        self.previous: _Previous | None = None
        self.previous_pose: np.ndarray | None = None  # the odometry's at the previous frame
        self.size = tuple(g.image_size)

    def forget(self) -> None:
        """Drop the previous frame (a frame lost in between: no turn can be measured across it)."""
        self.previous = self.previous_pose = None

    def measure_frame(self, t_s: float, result: DetectionResult | None, T_world_rover: np.ndarray) -> SeenTurn | None:
        """:meth:`measure` on a detector's result (None: a frame lost), the motion guessed from the odometry's poses."""
        if result is None or result.rectified_left is None:
            self.forget()
            return None
        before = self.previous_pose
        T_prev_now = np.eye(4) if before is None else np.linalg.inv(before) @ T_world_rover
        d = result.disparity
        trusted = None if d is None else d.confidence >= self.min_confidence
        return self.measure(t_s, result.rectified_left, None if d is None else d.disparity_px, trusted, T_prev_now)

    def snapshot(self) -> tuple:
        """What the next frame's measurement depends on, to :meth:`put_back` after a frame undone."""
        return self.previous, None if self.previous_pose is None else self.previous_pose.copy()

    def put_back(self, snapshot: tuple) -> None:
        """Remember again what :meth:`snapshot` took."""
        self.previous, pose = snapshot
        self.previous_pose = None if pose is None else pose.copy()

    def remember_pose(self, T_world_rover: np.ndarray) -> None:
        """The odometry's pose at the frame just measured, after its update (the next guess starts there)."""
        self.previous_pose = np.array(T_world_rover, dtype=np.float64)

    def to_dict(self) -> dict | None:
        """The frame remembered, JSON-ready (its image as PNG, lossless), or None."""
        p = self.previous
        if p is None or self.previous_pose is None:
            return None
        ok, png = cv2.imencode(".png", p.image)
        if not ok:
            return None
        return {
            "t_s": p.t_s,
            "image_png": base64.b64encode(png.tobytes()).decode("ascii"),
            "corners_px": p.corners_px[:, 0].tolist(),
            "points_m": p.points_m.tolist(),
            "pose": self.previous_pose.tolist(),
        }

    def restore(self, data: dict | None) -> None:
        """Remember the frame of :meth:`to_dict` (None: none).

        Raises:
            ValueError: When it is malformed: not an image of this camera's size, corners and
                points not alike, a value not finite.
        """
        self.forget()
        if data is None:
            return
        if not isinstance(data, dict) or set(data) != {"t_s", "image_png", "corners_px", "points_m", "pose"}:
            raise ValueError("visual_turn: must have exactly t_s, image_png, corners_px, points_m and pose")
        try:
            png = np.frombuffer(base64.b64decode(data["image_png"], validate=True), np.uint8)
            corners = np.array(data["corners_px"], dtype=np.float32).reshape(-1, 1, 2)
            points = np.array(data["points_m"], dtype=np.float64).reshape(-1, 3)
            pose = np.array(data["pose"], dtype=np.float64).reshape(4, 4)
            t_s = float(data["t_s"])
        except (TypeError, ValueError) as exc:
            raise ValueError(f"visual_turn: malformed ({exc})") from None
        image = cv2.imdecode(png, cv2.IMREAD_UNCHANGED) if png.size else None
        w, h = self.size
        if image is None or image.shape != (h, w) or image.dtype != np.uint8:
            raise ValueError(f"visual_turn: image_png must be a {w}x{h} 8-bit grey PNG")
        if corners.shape[0] != points.shape[0]:
            raise ValueError("visual_turn: corners_px and points_m must be as many")
        if not all(np.all(np.isfinite(a)) for a in (corners, points, pose)) or not np.isfinite(t_s):
            raise ValueError("visual_turn: every value must be a finite number")
        self.previous = _Previous(t_s=t_s, image=image, corners_px=corners, points_m=points)
        self.previous_pose = pose

    def measure(
        self,
        t_s: float,
        image: np.ndarray,
        disparity_px: np.ndarray | None,
        trusted: np.ndarray | None,
        T_prev_now: np.ndarray,
    ) -> SeenTurn | None:
        """The turn since the frame remembered, then remember this one.

        Args:
            t_s: This frame's time.
            image: (H, W) uint8 rectified left image, the camera's own grey.
            disparity_px: (H, W) this frame's disparity (NaN: none), or None when not matched.
            trusted: (H, W) bool, pixels whose disparity is trusted (not a depth edge), or None.
            T_prev_now: (4, 4) the odometry's rover motion from the previous frame to this one
                (where to start looking for each corner).
        """
        previous, self.previous = self.previous, None
        seen = None
        if previous is not None and previous.corners_px.shape[0] >= self.config.min_inliers:
            seen = self._turn(previous, image, T_prev_now)
        if disparity_px is not None:
            self.previous = self._corners(t_s, image, disparity_px, trusted)
        return seen

    def _corners(
        self, t_s: float, image: np.ndarray, disparity_px: np.ndarray, trusted: np.ndarray | None
    ) -> _Previous:
        c = self.config
        usable = disparity_px >= c.min_disparity_px  # NaN compares False: no depth, no corner
        if trusted is not None:
            usable &= trusted
        corners = cv2.goodFeaturesToTrack(
            image,
            maxCorners=c.max_corners,
            qualityLevel=c.corner_quality,
            minDistance=c.min_spacing_px,
            mask=usable.astype(np.uint8),
        )
        if corners is None:
            corners = np.empty((0, 1, 2), np.float32)
        u, v = corners[:, 0, 0], corners[:, 0, 1]
        d = disparity_px[np.rint(v).astype(int), np.rint(u).astype(int)]
        points = reproject_points(u, v, d, self.geometry)
        return _Previous(t_s=float(t_s), image=image, corners_px=corners.astype(np.float32), points_m=points)

    def _track(self, from_image: np.ndarray, to_image: np.ndarray, points: np.ndarray, guess: np.ndarray):
        """Pyramidal Lucas-Kanade from ``points`` of one image into the other, started at ``guess``."""
        c = self.config
        found, status, _ = cv2.calcOpticalFlowPyrLK(
            from_image,
            to_image,
            points,
            guess.copy(),
            winSize=(c.window_px, c.window_px),
            maxLevel=c.pyramid_levels,
            criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, c.iterations, c.step_px),
            flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
        )
        return found, status

    def _turn(self, previous: _Previous, image: np.ndarray, T_prev_now: np.ndarray) -> SeenTurn | None:
        c = self.config
        # the previous camera's points in this camera's frame, as the odometry has the motion
        T_now_prev = np.linalg.inv(self.T_rover_rect) @ np.linalg.inv(T_prev_now) @ self.T_rover_rect
        rvec_guess = cv2.Rodrigues(T_now_prev[:3, :3])[0]
        tvec_guess = T_now_prev[:3, 3].reshape(3, 1).copy()
        predicted, _ = cv2.projectPoints(previous.points_m, rvec_guess, tvec_guess, self.K, None)
        predicted = predicted.astype(np.float32)
        w, h = self.size
        inside = (
            (predicted[:, 0, 0] >= 0) & (predicted[:, 0, 0] < w) & (predicted[:, 0, 1] >= 0) & (predicted[:, 0, 1] < h)
        )
        if int(inside.sum()) < c.min_inliers:
            return None
        start, guess, points = previous.corners_px[inside], predicted[inside], previous.points_m[inside]
        found, status = self._track(previous.image, image, start, guess)
        back, back_status = self._track(image, previous.image, found, start)
        tracked = (
            (status.ravel() == 1)
            & (back_status.ravel() == 1)
            & (np.linalg.norm((back - start)[:, 0], axis=1) <= c.back_track_px)
        )
        if int(tracked.sum()) < c.min_inliers:
            return None
        points, pixels = points[tracked], found[tracked].astype(np.float64)
        ok, rvec, tvec, inliers = cv2.solvePnPRansac(
            points,
            pixels,
            self.K,
            None,
            rvec=rvec_guess.copy(),
            tvec=tvec_guess.copy(),
            useExtrinsicGuess=True,
            iterationsCount=100,
            reprojectionError=c.inlier_px,
            confidence=0.999,
            flags=cv2.SOLVEPNP_ITERATIVE,
        )
        if not ok or inliers is None or len(inliers) < c.min_inliers:
            return None
        index = inliers.ravel()
        points, pixels = points[index], pixels[index]
        rvec, tvec = cv2.solvePnPRefineLM(points, pixels, self.K, None, rvec, tvec)
        projected, jacobian = cv2.projectPoints(points, rvec, tvec, self.K, None)
        residuals = (projected[:, 0] - pixels[:, 0]).ravel()
        n = index.size
        sigma2 = float(residuals @ residuals) / max(2 * n - 6, 1)
        J = jacobian[:, :6]
        try:
            covariance = sigma2 * np.linalg.inv(J.T @ J)[:3, :3]
        except np.linalg.LinAlgError:
            return None
        # X_now = R X_prev + t: the camera turned by R^T; in the rover's axes M R^T M^T = Exp(-M rvec)
        M = self.T_rover_rect[:3, :3]
        rotation = -(M @ rvec.ravel())
        covariance = M @ covariance @ M.T + np.eye(3) * c.sigma_floor_rad**2
        return SeenTurn(rotation_rad=rotation, covariance_rad2=covariance, inliers=int(n), from_t_s=previous.t_s)
