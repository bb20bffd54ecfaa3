"""Typed, validated configuration of the per-frame detector: YAML sections become frozen dataclasses.

Each package defines the dataclasses of its own sections (this module holds the per-frame
detector's); ``opal.app.config`` composes them into the root config. Defaults live in the
dataclasses; ``configs/default.yaml`` states the same values for people to read and copy. The
loader and its checks are :mod:`opal.config_loader`.
"""

from __future__ import annotations

import importlib.util
import math
from dataclasses import dataclass
from typing import Literal

from opal.config_loader import require

# --------------------------------------------------------------------------------------------
# Sections of the per-frame detector. Thesis values as defaults (DESIGN.md table, table 6.2).


@dataclass(frozen=True, slots=True, kw_only=True)
class CameraConfig:
    """The stereo camera and its mount (OPAL-INT-04; SHRIMP)."""

    image_width_px: int = 640
    image_height_px: int = 480
    hfov_rad: float = math.radians(65.0)
    baseline_m: float = 0.040
    height_m: float = 0.10
    pitch_rad: float = 0.0
    roll_rad: float = 0.0

    def __post_init__(self) -> None:
        require(self.image_width_px >= 64, f"image_width_px: must be >= 64, got {self.image_width_px}")
        require(self.image_height_px >= 48, f"image_height_px: must be >= 48, got {self.image_height_px}")
        require(0 < self.hfov_rad < math.pi, f"hfov_rad: must be in (0, pi), got {self.hfov_rad}")
        require(0 < self.baseline_m <= 1.0, f"baseline_m: must be in (0, 1], got {self.baseline_m}")
        require(0 < self.height_m <= 2.0, f"height_m: must be in (0, 2], got {self.height_m}")
        for name in ("pitch_rad", "roll_rad"):
            value = getattr(self, name)
            require(abs(value) < math.pi / 4, f"{name}: must be within +-pi/4, got {value}")

    @property
    def focal_px(self) -> float:
        """Focal length of the ideal pinhole camera in pixels, from the horizontal FOV."""
        return self.image_width_px / (2.0 * math.tan(self.hfov_rad / 2.0))


@dataclass(frozen=True, slots=True, kw_only=True)
class PreprocessConfig:
    """Bilateral filter then CLAHE (thesis 6.2, OPAL-FUN-02)."""

    bilateral_diameter_px: int = 5
    bilateral_sigma_color: float = 25.0
    bilateral_sigma_space_px: float = 5.0
    clahe_clip_limit: float = 2.0
    clahe_tile_grid: int = 8

    def __post_init__(self) -> None:
        require(
            0 <= self.bilateral_diameter_px <= 25,
            f"bilateral_diameter_px: must be in [0, 25] (0 disables), got {self.bilateral_diameter_px}",
        )
        require(self.bilateral_sigma_color > 0, "bilateral_sigma_color: must be > 0")
        require(self.bilateral_sigma_space_px > 0, "bilateral_sigma_space_px: must be > 0")
        require(
            self.clahe_clip_limit >= 0,
            f"clahe_clip_limit: must be >= 0 (0 disables), got {self.clahe_clip_limit}",
        )
        require(1 <= self.clahe_tile_grid <= 64, "clahe_tile_grid: must be in [1, 64]")


@dataclass(frozen=True, slots=True, kw_only=True)
class RoiConfig:
    """Region of interest: Canny horizon cut, side and bottom bands (thesis 6.4)."""

    horizon_margin_px: int = 30
    canny_low: float = 50.0
    canny_high: float = 150.0
    side_margin_px: int = 8
    bottom_fraction: float = 0.125
    # match only the ROI's rows (the thesis measured time linear in area); False matches the
    # whole pair and cuts the ROI afterwards (a speed option, measured in benchmarks/RESULTS.md)
    crop_before_matching: bool = True

    def __post_init__(self) -> None:
        require(self.horizon_margin_px >= 0, "horizon_margin_px: must be >= 0")
        require(
            0 < self.canny_low < self.canny_high,
            f"canny_low: must be > 0 and below canny_high ({self.canny_high}), got {self.canny_low}",
        )
        require(self.side_margin_px >= 0, "side_margin_px: must be >= 0")
        require(
            0 <= self.bottom_fraction < 0.5,
            f"bottom_fraction: must be in [0, 0.5), got {self.bottom_fraction}",
        )


SgbmMode = Literal["SGBM", "HH", "SGBM_3WAY", "HH4"]


@dataclass(frozen=True, slots=True, kw_only=True)
class StereoConfig:
    """Semi-global block matching (thesis table 6.2) and its WLS post-filter."""

    min_disparity: int = 0
    num_disparities: int = 96
    block_size: int = 5
    p1_per_block_area: int = 8
    p2_per_block_area: int = 64
    disp12_max_diff: int = 0
    uniqueness_ratio: int = 5
    speckle_window_size: int = 0
    speckle_range: int = 0
    pre_filter_cap: int = 0
    mode: SgbmMode = "SGBM_3WAY"  # thesis HH; as accurate, faster, lighter (benchmarks/RESULTS.md)
    # WLS values measured, not the sample code's (benchmarks/RESULTS.md)
    wls_lambda: float = 500.0
    wls_sigma_color: float = 0.8
    wls_min_confidence: float = 0.5
    # the filter's confidence is zero this far round a depth edge, a small rock's top included;
    # None: OpenCV's own choice, (block + 1) / 2 (3 px for a 5 px block); smaller lost precision
    wls_discontinuity_radius_px: int | None = None
    # restore the rows that radius took off the top of an obstacle: low-confidence pixels right
    # above an obstacle's points, as many as the radius, whose disparity continues the face's
    # (its recall and precision: benchmarks/RESULTS.md)
    restore_rock_tops: bool = True
    # left-right check: "wls" runs a right matcher for the WLS filter's confidence (two SGBMs);
    # "sgbm" SGBM's own check and the depth-edge confidence of the left view: a speed option
    # (its accuracy and unsafe frames: benchmarks/RESULTS.md)
    left_right: Literal["wls", "sgbm"] = "wls"
    # match at 1/downscale of the resolution (area-averaged), disparity scaled back up: a speed
    # option, 4x fewer pixels and half the disparities at 2 (measured in benchmarks/RESULTS.md)
    downscale: int = 1
    # the right matcher (only the WLS confidence's left-right check) at 1/right_downscale: 1/8 of its
    # work at 2; a speed option (the test split's unsafe frames rose at 2: benchmarks/RESULTS.md)
    right_downscale: int = 1
    threads: int = 0  # OpenCV worker threads (cv2.setNumThreads, process-wide) when built; 0: one per core
    min_gradient: float = 1.5  # RMS grey levels a pixel along the rows (raw image): texture to match
    min_texture_snr: float = 1.0  # texture that shows the ground seen: its gradient at least the noise's
    obstacle_min_gradient: float = 3.0  # texture an obstacle's points need (they are few; the ground many)
    # nearer than this, texture at min_texture_snr of the frame's own noise is matched and may be
    # an obstacle's: a dark or smooth rock's face (issue 22). SGBM's errors on faint far ground
    # (true disparity 3-10 px, matched up to 9 px too near: upright patches) do not reach it.
    faint_texture_range_m: float = 1.0  # 0: the fixed gates everywhere
    faint_faces: bool = True  # farther, a found rock's faint face joined to it (faces.grow_faint_faces)
    hollow_faces: bool = True  # a face inside a rock's matched outline given a depth from it (opal.faces)
    texture_window_px: int = 7

    def __post_init__(self) -> None:
        require(
            self.num_disparities > 0 and self.num_disparities % 16 == 0,
            f"num_disparities: must be a positive multiple of 16, got {self.num_disparities}",
        )
        require(
            self.block_size % 2 == 1 and 1 <= self.block_size <= 11,
            f"block_size: must be odd and in [1, 11], got {self.block_size}",
        )
        require(
            0 < self.p1_per_block_area < self.p2_per_block_area,
            "p1_per_block_area: must be > 0 and below p2_per_block_area",
        )
        require(0 <= self.uniqueness_ratio <= 100, "uniqueness_ratio: must be in [0, 100]")
        require(self.pre_filter_cap >= 0, "pre_filter_cap: must be >= 0")
        require(self.left_right in ("wls", "sgbm"), f"left_right: must be wls or sgbm, got {self.left_right!r}")
        require(self.downscale in (1, 2, 4), f"downscale: must be 1, 2 or 4, got {self.downscale}")
        require(self.right_downscale in (1, 2), f"right_downscale: must be 1 or 2, got {self.right_downscale}")
        require(self.threads >= 0, f"threads: must be >= 0 (0: one per core), got {self.threads}")
        require(self.wls_lambda >= 0, "wls_lambda: must be >= 0")
        require(self.wls_sigma_color > 0, "wls_sigma_color: must be > 0")
        require(
            self.wls_discontinuity_radius_px is None or self.wls_discontinuity_radius_px >= 0,
            f"wls_discontinuity_radius_px: must be >= 0, got {self.wls_discontinuity_radius_px}",
        )
        require(self.min_gradient >= 0, f"min_gradient: must be >= 0, got {self.min_gradient}")
        require(self.min_texture_snr >= 0, f"min_texture_snr: must be >= 0, got {self.min_texture_snr}")
        require(
            self.faint_texture_range_m >= 0, f"faint_texture_range_m: must be >= 0, got {self.faint_texture_range_m}"
        )
        require(
            self.obstacle_min_gradient >= self.min_gradient,
            f"obstacle_min_gradient: must be >= min_gradient, got {self.obstacle_min_gradient}",
        )
        require(self.texture_window_px >= 3, "texture_window_px: must be >= 3")
        require(
            0 <= self.wls_min_confidence <= 1,
            f"wls_min_confidence: must be in [0, 1], got {self.wls_min_confidence}",
        )


@dataclass(frozen=True, slots=True, kw_only=True)
class GroundConfig:
    """Ground fit: Hough on V-disparity, RANSAC plane, curved profile, plausibility (thesis 6.6, 7.3).

    The plane is fitted in disparity space, d = alpha u + beta v + gamma, which is exactly a 3D
    plane and keeps the roll the gait gives the camera (a one-line V-disparity model cannot).
    """

    sample_stride_px: int = 3
    hough_votes_fraction: float = 0.15
    band_px: float = 3.0
    ransac_residual_px: float = 0.8
    ransac_max_trials: int = 200
    min_inlier_fraction: float = 0.15  # a rock filling the view near by leaves 20-30% ground
    suspect_inlier_fraction: float = 0.3  # below it the pair is checked for swapped halves first
    height_tolerance: float = 0.4  # camera height within (1 +- this) of the mount's
    attitude_tolerance_rad: float = 0.14  # 8 degrees around the IMU's attitude (slopes)
    attitude_range_rad: float = 0.21  # 12 degrees around the mount when no IMU is given
    profile_bin_px: int = 8
    profile_min_support: float = 0.4
    profile_max_slope_rad: float = 0.5  # ground rises at most 29 degrees: crater rims, not rock faces
    profile_max_offset_m: float = 0.3
    local_cell_m: float = 0.05  # top-view cells of the local ground
    local_window_m: float = 0.7  # wider than any rock the rover must see: the opening keeps ground only
    local_max_offset_m: float = 0.08
    local_min_support: float = 0.25  # a window judges the ground when this share of its cells saw some
    max_rock_depth_m: float = 0.5  # obstacle recovery band: the disparity spread of a rock this deep
    min_band_px: float = 1.5

    def __post_init__(self) -> None:
        require(1 <= self.sample_stride_px <= 16, "sample_stride_px: must be in [1, 16]")
        require(0 < self.hough_votes_fraction < 1, "hough_votes_fraction: must be in (0, 1)")
        require(self.band_px > 0 and self.ransac_residual_px > 0, "band_px: must be > 0")
        require(self.ransac_max_trials >= 10, "ransac_max_trials: must be >= 10")
        require(0 < self.min_inlier_fraction < 1, "min_inlier_fraction: must be in (0, 1)")
        require(
            self.min_inlier_fraction <= self.suspect_inlier_fraction <= 1,
            "suspect_inlier_fraction: must be in [min_inlier_fraction, 1]",
        )
        require(0 < self.height_tolerance < 1, "height_tolerance: must be in (0, 1)")
        require(0 < self.attitude_tolerance_rad < 0.8, "attitude_tolerance_rad: must be in (0, 0.8)")
        require(0 < self.attitude_range_rad < 0.8, "attitude_range_rad: must be in (0, 0.8)")
        require(self.profile_bin_px >= 2, "profile_bin_px: must be >= 2")
        require(0 < self.profile_min_support <= 1, "profile_min_support: must be in (0, 1]")
        require(0 <= self.profile_max_slope_rad < 1.4, "profile_max_slope_rad: must be in [0, 1.4)")
        require(self.profile_max_offset_m >= 0, "profile_max_offset_m: must be >= 0")
        require(self.max_rock_depth_m > 0 and self.min_band_px > 0, "max_rock_depth_m: must be > 0")
        require(0 < self.local_cell_m < self.local_window_m, "local_cell_m: must be in (0, local_window_m)")
        require(self.local_max_offset_m >= 0, "local_max_offset_m: must be >= 0")
        require(0 <= self.local_min_support <= 1, "local_min_support: must be in [0, 1]")


@dataclass(frozen=True, slots=True, kw_only=True)
class ClusterConfig:
    """Top-view clustering of obstacle points (thesis 6.7): lateral metres x disparity."""

    method: Literal["grid", "dbscan"] = "grid"
    cell_lateral_m: float = 0.02
    cell_disparity_px: float = 0.5
    min_area_m2: float = 0.0009  # of rock face above the base line: a 4 cm rock's (near: opal.cluster.dome_face_m2)
    min_obstacle_area_m2: float = 0.0001  # of it above the obstacle line: a cap, not a stray point
    split_valley_fraction: float = 0.25  # two rocks in line: a valley this deep in a cluster's disparities splits it
    silhouette_min_share: float = 0.1  # a cluster's pieces in the image smaller than this share are dropped
    merge_containment: float = 0.7
    nms_iou: float = 0.5

    def __post_init__(self) -> None:
        require(
            self.method != "dbscan" or importlib.util.find_spec("sklearn") is not None,
            "method: dbscan needs scikit-learn, which is not installed: pip install '.[dbscan]'",
        )
        require(self.cell_lateral_m > 0, "cell_lateral_m: must be > 0")
        require(self.cell_disparity_px > 0, "cell_disparity_px: must be > 0")
        require(self.min_area_m2 > 0, "min_area_m2: must be > 0")
        require(self.min_obstacle_area_m2 > 0, "min_obstacle_area_m2: must be > 0")
        require(0 <= self.split_valley_fraction < 1, "split_valley_fraction: must be in [0, 1)")
        require(0 <= self.silhouette_min_share <= 1, "silhouette_min_share: must be in [0, 1]")
        require(0 < self.merge_containment <= 1, "merge_containment: must be in (0, 1]")
        require(0 < self.nms_iou <= 1, "nms_iou: must be in (0, 1]")


@dataclass(frozen=True, slots=True, kw_only=True)
class StereoErrorConfig:
    """The detector's distance error: sigma^2 = (k z^2 / (f b))^2 + point_sigma^2 (thesis eq. 7.3).

    The thesis fitted k = 4.08 px to its own pipeline; this detector's k and floor are measured
    (the point wanders over the rock's face from frame to frame; figures: benchmarks/RESULTS.md).
    The default is twice the measured k; re-measure it on real clips (opal analyze).
    """

    k_px: float = 1.0
    point_sigma_m: float = 0.015

    def __post_init__(self) -> None:
        require(self.k_px > 0, f"k_px: must be > 0, got {self.k_px}")
        require(self.point_sigma_m >= 0, f"point_sigma_m: must be >= 0, got {self.point_sigma_m}")


@dataclass(frozen=True, slots=True, kw_only=True)
class ClassifyConfig:
    """Obstacle classification and distance (thesis 6.8, 6.9; OPAL-FUN-03)."""

    obstacle_height_m: float = 0.030
    base_height_m: float = 0.015  # rock base for the box and width: above the ground noise
    max_height_m: float = 1.0  # no rock on the path is taller; higher points are matching errors
    max_float_m: float = 0.02  # a "rock" whose lowest visible point floats higher is no rock
    max_range_m: float = 2.5  # farther, the stereo error exceeds any rock's size: not measured
    histogram_bin_m: float = 0.01
    histogram_min_points: int = 100
    histogram_min_fraction: float = 0.1  # far rocks have few points: the bin needs this share
    height_percentile: float = 98.0  # a cluster's height, robust to single wild points
    shaded_face_share: float = 0.8  # a column beside a rock unmatched in this share of its rows is its shaded face
    # a box grows over a faint face matched at the rock's disparity within this, above the base line
    # (opal.boxes.box_over_face); 0.5 px: the matcher's measured error over a face; 0: off
    face_tolerance_px: float = 0.5

    def __post_init__(self) -> None:
        require(self.face_tolerance_px >= 0, "face_tolerance_px: must be >= 0 (0: off)")
        require(self.obstacle_height_m > 0, "obstacle_height_m: must be > 0")
        require(0 < self.base_height_m <= self.obstacle_height_m, "base_height_m: must be in (0, obstacle_height_m]")
        require(self.max_height_m > self.obstacle_height_m, "max_height_m: must exceed obstacle_height_m")
        require(self.max_float_m > 0, "max_float_m: must be > 0")
        require(self.max_range_m > 0, "max_range_m: must be > 0")
        require(self.histogram_bin_m > 0, "histogram_bin_m: must be > 0")
        require(self.histogram_min_points >= 1, "histogram_min_points: must be >= 1")
        require(0 < self.histogram_min_fraction <= 1, "histogram_min_fraction: must be in (0, 1]")
        require(50 <= self.height_percentile <= 100, "height_percentile: must be in [50, 100]")
        require(0 < self.shaded_face_share <= 1, "shaded_face_share: must be in (0, 1]")


@dataclass(frozen=True, slots=True, kw_only=True)
class CorridorConfig:
    """What a frame must have seen of the ground to vouch for a clear path (``opal.corridor``).

    check_m: how far ahead the ground is checked, from the camera; it must reach past the stop
    line plus ``verify_margin_m`` and the distance margin (2 sigma), where a hidden rock changes
    the zone. cell_m: the top-view grid's cell, under the 3 cm of the smallest obstacle.
    lateral_m: the grid's half width, wider than the corridor and the widest rock beside it.
    verify_margin_m: the corridor must be seen this far past ``zones.stop_m``: the rover walks a
    5 cm step between photos (thesis 4.2.1), so a rock hidden farther is seen again before the line.
    """

    check_m: float = 1.0
    cell_m: float = 0.02
    lateral_m: float = 0.5
    verify_margin_m: float = 0.05

    def __post_init__(self) -> None:
        require(self.check_m > 0, f"check_m: must be > 0, got {self.check_m}")
        require(0 < self.cell_m <= self.check_m, f"cell_m: must be in (0, check_m], got {self.cell_m}")
        require(self.lateral_m >= self.cell_m, f"lateral_m: must be >= cell_m, got {self.lateral_m}")
        require(
            0 <= self.verify_margin_m < self.check_m,
            f"verify_margin_m: must be in [0, check_m), got {self.verify_margin_m}",
        )


@dataclass(frozen=True, slots=True, kw_only=True)
class VisualTurnConfig:
    """The turn between two frames as the left camera sees it (``opal.visual_turn``).

    max_corners: corners tracked a frame (the work grows with them). min_spacing_px: corners at
    least this far apart, spread over the view, not bunched on one rock's edge. corner_quality: a
    corner's strength (its structure tensor's smaller eigenvalue) relative to the frame's
    strongest, OpenCV's ``qualityLevel``: a ratio, so it holds at any brightness.
    window_px, pyramid_levels, iterations, step_px: Lucas-Kanade's window, pyramid, iterations a
    level and the step it stops at; started where the odometry puts a corner, it has only the
    gyro's error over a frame to find (0.5 deg/s of bias is 4 px).
    back_track_px: a corner tracked back must land this close to where it started: the
    tracker's own sub-pixel precision. inlier_px: reprojection error of an inlier of the
    camera's motion: the tracking's and the previous disparity's errors, under a pixel.
    min_inliers: fewer, no measurement. min_disparity_px: corners beyond focal x baseline / this
    are left out (their depth unknown). sigma_floor_rad: the least doubt of a frame's yaw: errors
    common to all corners (a quarter pixel at 502 px focal length) do not average out over them.
    """

    enabled: bool = True
    max_corners: int = 300
    min_spacing_px: float = 10.0
    corner_quality: float = 0.01
    window_px: int = 15
    pyramid_levels: int = 3
    iterations: int = 30
    step_px: float = 0.01
    back_track_px: float = 0.5
    inlier_px: float = 1.0
    min_inliers: int = 20
    min_disparity_px: float = 1.0
    sigma_floor_rad: float = 0.0008

    def __post_init__(self) -> None:
        for name, least in (("max_corners", 8), ("min_inliers", 6), ("iterations", 1)):
            require(getattr(self, name) >= least, f"{name}: must be >= {least}, got {getattr(self, name)}")
        require(self.window_px >= 5 and self.window_px % 2 == 1, f"window_px: odd, >= 5, got {self.window_px}")
        require(0 <= self.pyramid_levels <= 6, f"pyramid_levels: must be in [0, 6], got {self.pyramid_levels}")
        require(0 < self.corner_quality < 1, f"corner_quality: must be in (0, 1), got {self.corner_quality}")
        for name in ("min_spacing_px", "back_track_px", "inlier_px", "min_disparity_px", "sigma_floor_rad", "step_px"):
            require(getattr(self, name) > 0, f"{name}: must be > 0, got {getattr(self, name)}")


@dataclass(frozen=True, slots=True, kw_only=True)
class LimitsConfig:
    """Bounds on every input, checked before it is parsed or believed (issue 26).

    Sizes keep a file or message from taking the rover's 400 MB; the physical bounds refuse a
    value no sensor of the rover can give, so that one bad row cannot poison the memory (a time
    1e150 ahead would make every later frame "from the past"). Each bound says why its value.
    """

    # -- sizes, checked from the file's size or the message's prefix, before reading --------
    max_yaml_bytes: int = 1_048_576  # clip.yaml, calibration.yaml, a config: the default config is 12 KB
    max_yaml_nodes: int = 10_000  # counted with aliases expanded: the default config has 371
    max_nesting: int = 32  # JSON / YAML depth: our formats nest 6 deep at most (truth.json)
    max_json_bytes: int = 67_108_864  # truth.json: a mission (4,000 frames, thesis 4.2.1) of synth scenes is 22-55 MB
    max_json_elements: int = 4_000_000  # values in one JSON document: that truth has 1.1-2.7 M
    max_checkpoint_bytes: int = 67_108_864  # 256 tracks are 1.1 MB; 100,000 pending odometry rows 15 MB
    max_image_bytes: int = 16_777_216  # one encoded image: 640x480 BGR stored uncompressed is 0.92 MB
    max_image_pixels: int = 8_388_608  # a clip's or calibration's image size: the StereoPi's IMX219 is 3280x2464
    max_clip_frames: int = 1_000_000  # frames.csv rows: a 6-hour walking cycle filmed at 30 fps is 648,000
    max_log_rows: int = 1_200_000  # odometry.csv / imu.csv rows: 6 hours of IMU at 50 Hz is 1.08 M (67 MB)
    # -- time -----------------------------------------------------------------------------
    max_clock_s: float = 4_294_967_296.0  # |t_s|: 2^32 s, a clock of seconds since 1970 runs until 2106
    max_frame_step_s: float = 21_600.0  # between two frames: a walking day pauses 5.25 h to charge (thesis 4.2.1)
    max_log_lead_s: float = 80.0  # log rows after their frame: 6 s to take and send a pair + 73 s to process it
    max_camera_fps: float = 120.0  # frame numbers advance at most this fast: the camera's fastest mode
    # -- the sensors' physical range ------------------------------------------------------
    max_leg_rev_per_s: float = 5.0  # a leg's top speed: the Zebro walks at ~0.4 rev/s; 5 rev/s is 0.7 m/s
    leg_rev_jitter: float = 0.05  # revolutions a row may differ beyond that speed: the hall sensor's jitter
    max_leg_revolutions: float = 1_000_000.0  # |cumulative revolutions|: a mission's 200 m is 1,430
    max_gyro_rad_s: float = 34.9  # per axis: 2000 deg/s, the widest full scale of a MEMS gyro
    max_accel_m_s2: float = 235.4  # per axis: 24 g, the widest full scale of a MEMS accelerometer

    def __post_init__(self) -> None:
        for name in (
            "max_yaml_bytes",
            "max_yaml_nodes",
            "max_json_bytes",
            "max_json_elements",
            "max_checkpoint_bytes",
            "max_image_bytes",
            "max_image_pixels",
            "max_clip_frames",
            "max_log_rows",
        ):
            require(getattr(self, name) >= 1, f"{name}: must be >= 1, got {getattr(self, name)}")
        require(4 <= self.max_nesting <= 200, f"max_nesting: must be in [4, 200], got {self.max_nesting}")
        for name in (
            "max_clock_s",
            "max_frame_step_s",
            "max_log_lead_s",
            "max_camera_fps",
            "max_leg_rev_per_s",
            "max_leg_revolutions",
            "max_gyro_rad_s",
            "max_accel_m_s2",
        ):
            require(getattr(self, name) > 0, f"{name}: must be > 0, got {getattr(self, name)}")
        require(self.leg_rev_jitter >= 0, f"leg_rev_jitter: must be >= 0, got {self.leg_rev_jitter}")
