"""The ground: V-disparity Hough estimate, RANSAC plane and curved profile.

Thesis 6.6 fits one line in V-disparity. That line is a flat-world, zero-roll model: the gait
rolls the camera 1-2 degrees, which tilts the ground's disparity across each row by several
pixels, and the strips left over become wide, low false obstacles. A ground plane, however,
is *linear* in disparity space, d = alpha (u - cx) + beta (v - cy) + gamma, so it is fitted
there: a Hough line in the V-disparity of each vertical strip of the image (the thesis' step,
where roll only shifts the line between strips), one plane through the strips' lines, then
RANSAC (a few lines of numpy) on the points near it with every hypothesis checked for plausibility.
A per-distance height profile on top of the plane follows slopes and crater rims, limited to
slopes a ground can have, so a rock face is never absorbed into the ground.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import cv2
import numpy as np

from opal.cloud import StereoGeometry, reproject_points
from opal.config import GroundConfig
from opal.plane_fit import fit_plane_least_squares, fit_plane_ransac
from opal.roi import Roi
from opal.stereo import Disparity
from vocab.arrays import median, nonzero_rc

STRIPS = 6  # vertical strips for the per-strip V-disparity Hough


@dataclass(frozen=True, slots=True, kw_only=True)
class AttitudePrior:
    """The rover's attitude relative to the ground as expected for this frame.

    From the IMU (``measured=True``; the ground is taken as level, so a slope shows as a
    difference within ``attitude_tolerance_rad``), or nothing known (``measured=False``:
    pitch and roll 0 within ``attitude_range_rad``).
    """

    pitch_rad: float = 0.0
    roll_rad: float = 0.0
    measured: bool = False


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class GroundModel:
    """A fitted ground: a plane plus a height profile along the forward distance.

    Plane (rectified camera frame): points X with n . X = h, n the unit normal toward the
    ground, h the camera height; in disparity space d = alpha (u - cx) + beta (v - cy) + gamma.
    profile_forward_m, profile_height_m: (K,) local ground height above the plane against the
    forward distance along the plane (increasing), interpolated between, flat beyond.
    pitch_rad, roll_rad: the rover's attitude relative to this ground.
    """

    alpha: float
    beta: float
    gamma: float
    normal_camera: np.ndarray
    height_m: float
    pitch_rad: float
    roll_rad: float
    inlier_fraction: float
    profile_forward_m: np.ndarray
    profile_height_m: np.ndarray
    geometry: StereoGeometry

    @property
    def forward_camera(self) -> np.ndarray:
        """(3,) unit vector along the plane in the direction the camera looks."""
        n = self.normal_camera
        t = np.array([0.0, 0.0, 1.0]) - n[2] * n
        return t / np.linalg.norm(t)

    def plane_disparity(self, u_px: np.ndarray, v_px: np.ndarray) -> np.ndarray:
        """Disparity of the plane at rectified pixels (same shape as u_px)."""
        g = self.geometry
        return self.alpha * (u_px - g.cx_px) + self.beta * (v_px - g.cy_px) + self.gamma

    def plane_row(self, u_px: float, disparity_px: float) -> float:
        """The rectified row where the plane has ``disparity_px`` at column ``u_px`` (0: its vanishing line)."""
        g = self.geometry
        return g.cy_px + (disparity_px - self.gamma - self.alpha * (u_px - g.cx_px)) / self.beta

    def ground_row(self, u_px: float, disparity_px: float, *, offset_m: float = 0.0) -> float:
        """The rectified row where the ground (plane and profile) has ``disparity_px`` at column ``u_px``.

        Where the profile leaves the plane (a slope ahead) a rock's base is there, not on the
        plane. ``offset_m``: the local ground's height over the profile there, when known.
        """
        row = self.plane_row(u_px, disparity_px)
        n_x, n_y, n_z = (float(c) for c in self.normal_camera)
        if not (np.isfinite(row) and disparity_px > 0 and n_y > 0):
            return row
        g = self.geometry  # reproject_points and height_of for one point, in scalars: the box's hot path
        t_x, t_y, t_z = (float(c) for c in self.forward_camera)
        depth = g.focal_baseline / disparity_px
        x = (u_px - g.cx_px) * depth / g.focal_px
        for _ in range(2):  # the profile varies slowly with the row: two steps settle it
            y = (row - g.cy_px) * depth / g.focal_px
            above_plane = self.height_m - (x * n_x + y * n_y + depth * n_z)
            local = float(np.interp(x * t_x + y * t_y + depth * t_z, self.profile_forward_m, self.profile_height_m))
            # one row down lowers a point at this depth by (depth / f) n_y above the plane
            row += (above_plane - local - offset_m) * g.focal_px / (depth * n_y)
        return row

    def height_of(self, points_camera_m: np.ndarray) -> np.ndarray:
        """(N,) height of (N, 3) camera-frame points above the local ground (profile included)."""
        above_plane = self.height_m - points_camera_m @ self.normal_camera
        forward = points_camera_m @ self.forward_camera
        local = np.interp(forward, self.profile_forward_m, self.profile_height_m)
        return above_plane - local


@dataclass(frozen=True, slots=True, kw_only=True)
class GroundFit:
    """The outcome of a ground fit: a model, or why there is no plausible ground (status 10)."""

    model: GroundModel | None
    reason: str = ""


def _plane_from_disparity(
    alpha: float | np.ndarray, beta: float | np.ndarray, gamma: float | np.ndarray, geometry: StereoGeometry
) -> tuple[np.ndarray, float | np.ndarray]:
    """Normal (toward the ground) and camera height of disparity-space planes.

    Args:
        alpha, beta, gamma: One plane's coefficients, or (N,) arrays of them.
        geometry: The rectified camera.

    Returns:
        (3,) or (N, 3) unit normals, and the camera height(s) in metres (inf for no plane).
    """
    b, f = geometry.baseline_m, geometry.focal_px
    w = np.stack(
        np.broadcast_arrays(
            np.asarray(alpha, np.float64), np.asarray(beta, np.float64), np.asarray(gamma, np.float64) / f
        ),
        axis=-1,
    )  # = (b / h) n
    norm = np.linalg.norm(w, axis=-1)
    good = np.isfinite(norm) & (norm > 0)
    safe = np.where(good, norm, 1.0)
    normal = np.where(good[..., None], w / safe[..., None], np.array([0.0, 1.0, 0.0]))
    height = np.where(good, b / safe, np.inf)
    return normal, height[()]


def _attitude_of(normal_camera: np.ndarray, geometry: StereoGeometry) -> tuple[float | np.ndarray, float | np.ndarray]:
    """Rover pitch and roll relative to grounds with these (3,) or (N, 3) downward camera-frame normals."""
    up_rover = -(normal_camera @ geometry.T_rover_camera[:3, :3].T)
    pitch = np.arctan2(-up_rover[..., 0], up_rover[..., 2])
    roll = np.arctan2(up_rover[..., 1], up_rover[..., 2])
    return pitch[()], roll[()]


def expected_plane(prior: AttitudePrior, geometry: StereoGeometry) -> tuple[float, float, float, float]:
    """(alpha, beta, gamma, camera height) of the ground the prior attitude predicts."""
    c, s = np.cos(prior.pitch_rad), np.sin(prior.pitch_rad)
    cr, sr = np.cos(prior.roll_rad), np.sin(prior.roll_rad)
    # up = (Ry(pitch) Rx(roll))^T e_z, the ground's up direction seen from the rover
    up_rover = np.array([-s * cr, sr, c * cr])
    up_rover /= np.linalg.norm(up_rover)
    R_camera_rover = geometry.T_rover_camera[:3, :3].T
    n = -(R_camera_rover @ up_rover)
    h = float(up_rover @ geometry.T_rover_camera[:3, 3])  # the rover origin is on the ground
    b, f = geometry.baseline_m, geometry.focal_px
    return b * n[0] / h, b * n[1] / h, b * n[2] * f / h, h


def _implausible(
    alpha: float | np.ndarray,
    beta: float | np.ndarray,
    gamma: float | np.ndarray,
    geometry: StereoGeometry,
    prior: AttitudePrior,
    nominal_height_m: float,
    config: GroundConfig,
) -> tuple[np.ndarray, np.ndarray]:
    """Whether planes are no ground the rover can stand on: (wrong height, wrong attitude), each () or (N,) bool.

    The camera must be within ``height_tolerance`` of its nominal height above the plane, and
    the rover's pitch and roll on it within the IMU's tolerance (or the mount's range without one).
    """
    normal, height = _plane_from_disparity(alpha, beta, gamma, geometry)
    wrong_height = ~(np.abs(height - nominal_height_m) <= config.height_tolerance * nominal_height_m)
    pitch, roll = _attitude_of(normal, geometry)
    tolerance = config.attitude_tolerance_rad if prior.measured else config.attitude_range_rad
    wrong_attitude = (np.abs(pitch - prior.pitch_rad) > tolerance) | (np.abs(roll - prior.roll_rad) > tolerance)
    return wrong_height, wrong_attitude


def _plausible(
    alpha: float,
    beta: float,
    gamma: float,
    geometry: StereoGeometry,
    prior: AttitudePrior,
    nominal_height_m: float,
    config: GroundConfig,
) -> str:
    """'' when the plane is a ground the rover can stand on, else why not."""
    wrong_height, wrong_attitude = _implausible(alpha, beta, gamma, geometry, prior, nominal_height_m, config)
    normal, height = _plane_from_disparity(alpha, beta, gamma, geometry)
    if wrong_height:
        return f"camera {height:.3f} m above the fitted ground, expected {nominal_height_m:.3f} m"
    if wrong_attitude:
        pitch, roll = _attitude_of(normal, geometry)
        tolerance = config.attitude_tolerance_rad if prior.measured else config.attitude_range_rad
        return (
            f"fitted ground pitch {np.degrees(pitch):.1f} deg, roll {np.degrees(roll):.1f} deg; "
            f"expected {np.degrees(prior.pitch_rad):.1f}, {np.degrees(prior.roll_rad):.1f} "
            f"within {np.degrees(tolerance):.0f} deg"
        )
    return ""


def _hough_line(
    u: np.ndarray, v: np.ndarray, d: np.ndarray, rows: tuple[int, int], max_d: int, config: GroundConfig
) -> list[tuple[float, float]]:
    """Candidate ground lines d = slope * v + offset of one strip's V-disparity, by votes."""
    top, bottom = rows
    n_rows = bottom - top
    if u.size < 50 or n_rows < 8:
        return []
    cells = (v.astype(np.int64) - top) * max_d + np.clip(np.rint(d).astype(np.int64), 0, max_d - 1)
    vdisp = np.bincount(cells, minlength=n_rows * max_d).astype(np.float32).reshape(n_rows, max_d)
    # each row's strong cells vote; rows near the camera hold more pixels, so normalise per row
    row_max = vdisp.max(axis=1, keepdims=True)
    binary = ((vdisp >= np.maximum(2.0, 0.3 * row_max)) & (vdisp > 0)).astype(np.uint8) * 255
    votes = max(int(config.hough_votes_fraction * n_rows), 8)
    lines = cv2.HoughLines(binary, 1, np.pi / 360, votes)
    if lines is None:
        return []
    candidates = []
    for rho, theta in lines[:, 0, :]:
        c, s = np.cos(theta), np.sin(theta)
        if abs(c) < 1e-6:
            continue
        # x cos + y sin = rho, x = d, y = v - top  ->  d = (rho - (v - top) sin) / cos
        slope = -s / c
        offset = rho / c + top * s / c
        if slope > 0:  # the ground's disparity grows toward the bottom of the image
            candidates.append((float(slope), float(offset)))
    return candidates


def _initial_plane(
    u: np.ndarray,
    v: np.ndarray,
    d: np.ndarray,
    roi: Roi,
    geometry: StereoGeometry,
    prior: AttitudePrior,
    nominal_height_m: float,
    max_d: int,
    config: GroundConfig,
) -> tuple[float, float, float] | None:
    """Per-strip Hough lines -> one plane (roll from the lines' offsets across the strips)."""
    edges = np.linspace(roi.left, roi.right, STRIPS + 1)
    centres, slopes, offsets = [], [], []
    a0 = expected_plane(prior, geometry)[0]
    for left, right in zip(edges[:-1], edges[1:]):
        inside = (u >= left) & (u < right)
        centre = 0.5 * (left + right)
        for slope, offset in _hough_line(u[inside], v[inside], d[inside], (roi.horizon_row, roi.bottom), max_d, config):
            # as a plane through this strip's centre with the prior's roll
            beta = slope
            gamma = offset + slope * geometry.cy_px - a0 * (centre - geometry.cx_px)
            if not _plausible(a0, beta, gamma, geometry, prior, nominal_height_m, config):
                centres.append(centre)
                slopes.append(beta)
                offsets.append(offset + slope * geometry.cy_px)  # d at (strip centre, cy)
                break
    if len(centres) < 2:
        return None
    centres, slopes, offsets = map(np.asarray, (centres, slopes, offsets))
    # d(strip centre, cy) = alpha (centre - cx) + gamma: a line across the strips
    alpha, gamma = np.polyfit(centres - geometry.cx_px, offsets, 1)
    return float(alpha), float(np.median(slopes)), float(gamma)


def fit_ground(
    disparity: Disparity,
    roi: Roi,
    geometry: StereoGeometry,
    *,
    prior: AttitudePrior,
    nominal_height_m: float,
    min_confidence: float,
    config: GroundConfig,
) -> GroundFit:
    """Fit the ground of one frame.

    Args:
        disparity: The frame's disparity, full image size, NaN where invalid or outside the ROI.
        roi: The region matched; the ground is sought below ``roi.horizon_row``.
        geometry: The rectified camera.
        prior: The attitude the IMU gives, or none.
        nominal_height_m: The camera's height above the ground under the rover (the mount's).
        min_confidence: WLS confidence below which a pixel does not vote.

    Returns:
        The model, or no model with the reason (the caller reports status 10).
    """
    stride = config.sample_stride_px
    sub = disparity.disparity_px[roi.horizon_row : roi.bottom : stride, roi.left : roi.right : stride]
    conf = disparity.confidence[roi.horizon_row : roi.bottom : stride, roi.left : roi.right : stride]
    rows, cols = nonzero_rc(np.isfinite(sub) & (sub > 0) & (conf >= min_confidence))
    if rows.size < 200:
        return GroundFit(model=None, reason=f"only {rows.size} usable disparities below the horizon")
    v = (roi.horizon_row + rows * stride).astype(np.float64)
    u = (roi.left + cols * stride).astype(np.float64)
    d = sub[rows, cols].astype(np.float64)
    max_d = int(np.ceil(np.nanmax(d))) + 2

    X = np.stack([u - geometry.cx_px, v - geometry.cy_px], axis=1)
    initial = _initial_plane(u, v, d, roi, geometry, prior, nominal_height_m, max_d, config)
    near = np.ones(d.size, dtype=bool)  # no Hough estimate: RANSAC searches every point
    if initial is not None:
        a0, b0, g0 = initial
        near = np.abs(d - (a0 * X[:, 0] + b0 * X[:, 1] + g0)) <= config.band_px
        if near.sum() < 50:
            near[:] = True

    def plausible(alpha: np.ndarray, beta: np.ndarray, gamma: np.ndarray) -> np.ndarray:
        wrong_height, wrong_attitude = _implausible(alpha, beta, gamma, geometry, prior, nominal_height_m, config)
        return ~(wrong_height | wrong_attitude)

    plane = fit_plane_ransac(
        X[near], d[near], plausible, residual_px=config.ransac_residual_px, max_trials=config.ransac_max_trials, seed=0
    )
    if plane is None:  # every hypothesis implausible: say what the data's best plane was
        reason = _plausible(*fit_plane_least_squares(X[near], d[near]), geometry, prior, nominal_height_m, config)
        return GroundFit(model=None, reason=f"no plausible ground plane: {reason or 'no consensus'}")
    alpha, beta, gamma = plane
    reason = _plausible(alpha, beta, gamma, geometry, prior, nominal_height_m, config)
    plane_d = alpha * X[:, 0] + beta * X[:, 1] + gamma
    inliers = np.abs(d - plane_d) <= config.ransac_residual_px
    fraction = float(inliers.mean())
    if reason:
        return GroundFit(model=None, reason=reason)
    if fraction < config.min_inlier_fraction:
        return GroundFit(model=None, reason=f"only {100 * fraction:.0f}% of the disparities fit a ground plane")
    normal, height = _plane_from_disparity(alpha, beta, gamma, geometry)
    pitch, roll = _attitude_of(normal, geometry)
    base = GroundModel(
        alpha=alpha,
        beta=beta,
        gamma=gamma,
        normal_camera=normal,
        height_m=height,
        pitch_rad=pitch,
        roll_rad=roll,
        inlier_fraction=fraction,
        profile_forward_m=np.zeros(1),
        profile_height_m=np.zeros(1),
        geometry=geometry,
    )
    forward, heights = _fit_profile(u, v, d, base, roi, config)
    return GroundFit(model=dataclasses.replace(base, profile_forward_m=forward, profile_height_m=heights))


# a band's level is the one most of the view's width agrees on: a 20 cm rock at 1 m covers 100 px, 3 strips of 16
PROFILE_STRIPS = 16


def _fit_profile(
    u: np.ndarray, v: np.ndarray, d: np.ndarray, plane: GroundModel, roi: Roi, config: GroundConfig
) -> tuple[np.ndarray, np.ndarray]:
    """The ground's height above the plane against forward distance, followed from near to far.

    The plane is the near ground's; a slope that starts ahead, a crater's rim or a crest leaves
    it by more than a gate about the plane allows (10 degrees from 0.8 m on: 17 cm at 1.8 m,
    and every point there stood up as an obstacle). So the bands of image rows are taken from
    the nearest up, and a band's ground is the first of these with support
    (``profile_min_support``): its points within a tolerance of the plane (2 px of disparity, or
    a quarter of the camera's height: a 2.5 cm step, under the obstacle line); of the last
    band's level; of the last level plus the steepest rise a ground has
    (``profile_max_slope_rad``) over the forward distance between, at most one band's own depth
    (ground not seen between, behind a rock, is not assumed to have risen). Flat ground keeps
    the plane's gate, where a rock's lower points cannot lift the level band after band.

    The band's level is the median over the strips of the view's width of each strip's median
    (:func:`_level_across`): where the ground is faint and the rocks are textured, most of a
    band's matches can be on rocks, but they cover a few strips. It is limited to the steepest
    rise from every level before it, plus the stereo noise of its range once (a limit from the
    last level alone would let that noise ratchet it up a rock's face, band by band). A rock's
    face stands at one forward distance: a band no farther than the last is skipped.
    """
    geometry = plane.geometry
    order = np.argsort(v, kind="stable")  # the bands are runs of rows: one sort, then slices
    u, v, d = u[order], v[order], d[order]
    points = reproject_points(u, v, d, geometry)
    forward_all = points @ plane.forward_camera
    height_all = plane.height_m - points @ plane.normal_camera
    strip_all = np.clip((u - roi.left) * PROFILE_STRIPS // max(roi.right - roi.left, 1), 0, PROFILE_STRIPS - 1).astype(
        np.int64
    )
    slope = np.tan(config.profile_max_slope_rad)
    forward_m: list[float] = []
    height_m: list[float] = []
    for bottom in range(roi.bottom, roi.horizon_row, -config.profile_bin_px):
        in_bin = slice(*np.searchsorted(v, [bottom - config.profile_bin_px, bottom]))
        count = in_bin.stop - in_bin.start
        if count < 20:
            continue
        forward, height = forward_all[in_bin], height_all[in_bin]
        tolerance = np.maximum(2.0 * plane.height_m * forward / geometry.focal_baseline, 0.25 * plane.height_m)
        last_f, last_h = (forward_m[-1], height_m[-1]) if forward_m else (None, 0.0)
        needed = max(config.profile_min_support * count, 15)
        agree = np.abs(height) <= tolerance  # the plane's level, while the band agrees with it
        if agree.sum() < needed:  # the ground has left it: the last level's, then by as much as it can rise
            agree = np.abs(height - last_h) <= tolerance
        if agree.sum() < needed and last_f is not None:
            depth = config.profile_bin_px * forward**2 / (geometry.focal_px * plane.height_m)  # z^2 / (f h) a row
            agree = np.abs(height - last_h) <= tolerance + slope * np.minimum(np.abs(forward - last_f), depth)
        if agree.sum() < needed:
            continue
        f = float(median(forward[agree]))
        level = _level_across(height[agree], strip_all[in_bin][agree])
        # the height noise at this range: sigma_d ~ 0.5 px -> z^2 / (f b) * 0.5 * h / z
        noise = 2.0 * 0.5 * f * plane.height_m / geometry.focal_baseline
        if last_f is not None:
            if f <= last_f:
                continue
            run = slope * (f - np.asarray(forward_m))
            level = float(
                np.clip(level, np.max(np.asarray(height_m) - run) - noise, np.min(np.asarray(height_m) + run) + noise)
            )
        forward_m.append(f)
        height_m.append(float(np.clip(level, -config.profile_max_offset_m, config.profile_max_offset_m)))
    if not forward_m:
        return np.zeros(1), np.zeros(1)
    return np.asarray(forward_m), np.asarray(height_m)


def _level_across(height: np.ndarray, strip: np.ndarray) -> float:
    """The median of the strips' median heights, of the strips with 3 points or more (else of all points)."""
    ordered = height[np.lexsort((height, strip))]  # by strip, then by height
    counts = np.bincount(strip, minlength=PROFILE_STRIPS)
    starts = np.cumsum(counts) - counts
    voting = counts >= 3
    if not voting.any():
        return float(median(height))
    lo = starts[voting] + (counts[voting] - 1) // 2
    hi = starts[voting] + counts[voting] // 2
    return float(median((ordered[lo] + ordered[hi]) / 2))
