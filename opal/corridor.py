"""How far ahead a frame actually saw the walking corridor's ground (DESIGN.md: ``clear`` needs it).

"No obstacle found" is no evidence of a clear path: a rock whose face the matcher could not
trust, a shadow, a patch of unmatched pixels, is simply not seen. A frame therefore vouches for
the corridor only as far as it observed it: every stretch of the corridor's ground must be
covered by pixels judged ground (matched, trusted, under the obstacle line) or by a detected
obstacle. Anything else there (unmatched, untrusted, or taller than the obstacle line without
being a detection) could hide a rock when it is large enough to cover the smallest obstacle's
face at that distance.

The test, for each pixel of the corridor's ground (the ground plane's point under the pixel,
within the corridor's half width): a rock standing there and reaching over the obstacle line
shows its face above the line in the rows ``min_obstacle_m * f / z`` and more above the
ground's row. Looking over a free corridor, those rows see the ground behind (under the line:
free); with a rock there, they see its face (over the line, or unmatched when it has no
texture). The window is the band of face between the obstacle line and half as high again
(``_FACE_ABOVE_LINE``), as wide as the line is high; when at least ``hide_share`` of it is not
observed free, a rock could stand there unseen. (Below the line a rock's face and the ground
both count as free: nothing there tells them apart.) The corridor is verified up to the
nearest such point, or the nearest detected obstacle in it.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from opal.cloud import StereoGeometry, reproject_points
from opal.ground import GroundModel
from opal.roi import Roi

_STRIDE_PX = 2  # ground pixels tested on every second row and column: windows overlap anyway
# the window's band of face: from the obstacle line to half as high again over it, the face a
# rock a little over the line shows above it (4.5 cm2 for a 3 cm line: the detector's own
# smallest face over the line is 1 cm2)
_FACE_ABOVE_LINE = 0.5


@dataclass(frozen=True, slots=True, kw_only=True)
class CorridorView:
    """What a frame saw of the corridor, forward distances from the camera in metres.

    near_m: the nearest corridor ground in both views (nearer is under the view or outside
        the right camera's: the blind zone);
    verified_m: the corridor's ground observed from ``near_m`` up to here (``near_m`` when
    not even its nearest stretch was; 0 when no corridor ground is in view at all).
    """

    near_m: float
    verified_m: float


def occluded_ground(disparity_px: np.ndarray, ground_disparity_px: np.ndarray, *, tolerance_px: float = 1.0
                    ) -> np.ndarray:
    """The unmatched left-view pixels whose ground the right camera cannot see past a nearer surface.

    A left pixel u seeing the ground at disparity g shows in the right view at u - g; a matched
    pixel u' > u with u' - d(u') below that stands in front of it on the right camera's ray (the
    right camera's shadow of a rock or pebble, to the left of it in the left view). Such a pixel
    is not matched because it cannot be, not because of what stands there: what the shadow can
    hide is behind the surface that casts it and lower than its top.

    Args:
        disparity_px: (H, W) float disparity of the left view, NaN where unmatched.
        ground_disparity_px: (H, W) the ground's disparity at each pixel (NaN or <= 0 above it).
        tolerance_px: The matching noise allowed on the occluder's disparity.

    Returns:
        (H, W) bool, unmatched pixels in the right camera's shadow.
    """
    if disparity_px.shape != ground_disparity_px.shape or disparity_px.ndim != 2:
        raise ValueError(f"disparity_px and ground_disparity_px must be (H, W) alike, got {disparity_px.shape} and "
                         f"{ground_disparity_px.shape}")
    h, w = disparity_px.shape
    columns = np.arange(w, dtype=np.float32)[None, :]
    right_column = np.where(np.isfinite(disparity_px), columns - disparity_px, np.inf).astype(np.float32)
    # the leftmost right-view column reached by any matched pixel to the right of each pixel
    reached = np.minimum.accumulate(right_column[:, ::-1], axis=1)[:, ::-1]
    nearest_right = np.full((h, w), np.inf, np.float32)
    nearest_right[:, :-1] = reached[:, 1:]
    with np.errstate(invalid="ignore"):
        shadowed = nearest_right < columns - ground_disparity_px - tolerance_px
    return shadowed & ~np.isfinite(disparity_px) & (ground_disparity_px > 0)


def verify_corridor(observed: np.ndarray, ground: GroundModel, geometry: StereoGeometry, roi: Roi, *,
                    half_width_m: float, min_obstacle_m: float, max_range_m: float, hide_share: float,
                    obstacle_m: float = np.inf) -> CorridorView:
    """Measure how far the corridor's ground was observed in one frame.

    Args:
        observed: (H, W) bool, rectified left view: pixels judged free (matched, trusted, under
            the obstacle line) or part of a detected obstacle.
        ground: The frame's ground model (its plane locates the corridor in the image).
        geometry: The rectified camera and its mount.
        roi: The matched region; outside it nothing is observed.
        half_width_m: The corridor's half width about the rover's x axis.
        min_obstacle_m: The smallest obstacle's height (and width) that must not hide.
        max_range_m: Farther is not measured.
        hide_share: The share of a smallest obstacle's window that, unobserved, could hide it.
        obstacle_m: Forward distance of the nearest detected obstacle in the corridor: nothing
            behind it is seen.

    Returns:
        The corridor's nearest ground in view and how far it was verified.
    """
    if observed.ndim != 2 or observed.dtype != bool:
        raise ValueError(f"observed must be (H, W) bool, got {observed.shape} {observed.dtype}")
    h, w = observed.shape
    v, u = np.mgrid[roi.top:roi.bottom:_STRIDE_PX, roi.left:roi.right:_STRIDE_PX]
    u, v = u.ravel().astype(np.float64), v.ravel().astype(np.float64)
    d_ground = ground.plane_disparity(u, v)
    below_horizon = d_ground > geometry.focal_baseline / max_range_m
    u, v, d_ground = u[below_horizon], v[below_horizon], d_ground[below_horizon]
    T = geometry.T_rover_camera
    points = reproject_points(u, v, d_ground, geometry) @ T[:3, :3].T + T[:3, 3]
    forward = points[:, 0] - T[0, 3]
    # left of column d the right camera does not see a point at disparity d: that ground, like
    # the ground under the view, is known only from memory
    overlap = np.ceil(d_ground)
    inside = (np.abs(points[:, 1]) <= half_width_m) & (forward > 0) & (u >= overlap + roi.left)
    if not inside.any():
        return CorridorView(near_m=0.0, verified_m=0.0)
    u, v, d_ground, forward, overlap = u[inside], v[inside], d_ground[inside], forward[inside], overlap[inside]
    # the obstacle line stands size_px rows over this ground point: z = f b / d, so
    # min_obstacle_m * f / z = min_obstacle_m * d / b; the window is as wide as that
    size = np.maximum(np.rint(min_obstacle_m * d_ground / geometry.baseline_m), 1).astype(np.int64)
    band = np.maximum(np.rint(_FACE_ABOVE_LINE * size), 1).astype(np.int64)
    unseen = np.zeros((h, w), np.uint8)
    unseen[roi.top:roi.bottom, roi.left:roi.right] = ~observed[roi.top:roi.bottom, roi.left:roi.right]
    total = cv2.integral(unseen)  # (H + 1, W + 1): sums over [0, r) x [0, c)
    ui, vi = u.astype(np.int64), v.astype(np.int64)
    r1 = np.maximum(vi + 1 - size, roi.top + 1)
    r0 = np.maximum(r1 - band, roi.top)
    c0 = np.maximum(ui - size // 2, overlap.astype(np.int64) + roi.left)
    c1 = np.minimum(ui - size // 2 + size, roi.right)
    area = (r1 - r0) * (c1 - c0)
    hidden = total[r1, c1] - total[r0, c1] - total[r1, c0] + total[r0, c0]
    could_hide = hidden >= hide_share * area
    near = float(forward.min())
    verified = min(float(forward[could_hide].min()) if could_hide.any() else max_range_m, obstacle_m, max_range_m)
    return CorridorView(near_m=near, verified_m=max(verified, near))
