"""Stereo matching: StereoSGBM (thesis table 6.2) with a confidence-aware WLS post-filter.

The WLS filter (``cv2.ximgproc``) smooths the disparity along image edges and, given the right
view's disparity, computes a left-right confidence. It also fills textureless regions with a
neighbour's disparity: black sky, shadows, the gaps between rocks. Those fills are how phantom
rocks, inflated boxes and bridges between rocks in line are made, so every pixel the raw
matcher left invalid stays invalid (NaN), and the confidence goes out with the disparity.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np

from opal.config import StereoConfig
from opal.roi import Roi

MODES = {
    "SGBM": cv2.STEREO_SGBM_MODE_SGBM,
    "HH": cv2.STEREO_SGBM_MODE_HH,
    "SGBM_3WAY": cv2.STEREO_SGBM_MODE_SGBM_3WAY,
    "HH4": cv2.STEREO_SGBM_MODE_HH4,
}


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Disparity:
    """A disparity map of the left view.

    disparity_px: (H, W) float32 sub-pixel disparity, NaN where invalid.
    confidence: (H, W) float32 in [0, 1], the WLS filter's left-right confidence (1 where it
        was not computed).
    """

    disparity_px: np.ndarray
    confidence: np.ndarray

    def __post_init__(self) -> None:
        if self.disparity_px.ndim != 2 or self.disparity_px.shape != self.confidence.shape:
            raise ValueError(
                f"disparity_px and confidence must be (H, W) alike, got {self.disparity_px.shape} "
                f"and {self.confidence.shape}"
            )
        self.disparity_px.setflags(write=False)
        self.confidence.setflags(write=False)

    @property
    def valid(self) -> np.ndarray:
        """(H, W) bool: pixels with a disparity."""
        return np.isfinite(self.disparity_px)


def create_matcher(config: StereoConfig) -> cv2.StereoSGBM:
    """Return a StereoSGBM configured as in thesis table 6.2 (P1, P2 scale with the block area)."""
    area = config.block_size * config.block_size
    return cv2.StereoSGBM_create(
        minDisparity=config.min_disparity,
        numDisparities=config.num_disparities,
        blockSize=config.block_size,
        P1=config.p1_per_block_area * area,
        P2=config.p2_per_block_area * area,
        disp12MaxDiff=config.disp12_max_diff,
        uniquenessRatio=config.uniqueness_ratio,
        speckleWindowSize=config.speckle_window_size,
        speckleRange=config.speckle_range,
        preFilterCap=config.pre_filter_cap,
        mode=MODES[config.mode],
    )


class StereoMatcher:
    """SGBM plus WLS, built once (matchers and filter are reused frame after frame)."""

    def __init__(self, config: StereoConfig) -> None:
        self.config = config
        self.scale = config.downscale
        # the matchers see the downscaled pair: the disparity range shrinks with it (the block not)
        config = _coarser(config, self.scale, block_px=config.block_size)
        self._matching = config
        # createDisparityWLSFilter(matcher) quietly turns the matcher's own checks off
        # (uniqueness 0, speckle window 0, disp12MaxDiff 1e6), so the filter is built from a
        # throw-away copy and the matchers keep the configured checks
        self.left = create_matcher(config)
        self.right = None
        if config.left_right == "wls":
            self.wls = cv2.ximgproc.createDisparityWLSFilter(create_matcher(config))
            self.right_scale = config.right_downscale
            self.right = cv2.ximgproc.createRightMatcher(create_matcher(_coarser(config, self.right_scale)))
            if config.wls_discontinuity_radius_px is not None:
                self.wls.setDepthDiscontinuityRadius(config.wls_discontinuity_radius_px)
            self.wls.setLambda(config.wls_lambda)
            self.wls.setSigmaColor(config.wls_sigma_color)
        else:  # one matcher: SGBM's own left-right check, the filter's depth-edge term from the left view
            if config.disp12_max_diff <= 0:
                self.left.setDisp12MaxDiff(1)
            self._radius = discontinuity_radius_px(replace(config, downscale=1))
        # SGBM leaves the first min + num disparities columns empty (no room to search); padded
        # on the left, every column is matched where its match is in view (a near rock at the
        # left edge is otherwise never seen), and the padding is cut off again
        self._pad = config.min_disparity + config.num_disparities

    def compute_raw(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        """Plain SGBM: (H, W) float32 disparity, NaN where the matcher found none."""
        raw = self.left.compute(*self._prepare(left, right))[:, self._pad :]
        return self._up(_to_float(raw, self._matching.min_disparity), left.shape, disparity=True)

    def compute(self, left: np.ndarray, right: np.ndarray) -> Disparity:
        """SGBM, WLS filter with left-right confidence, raw-invalid pixels kept invalid.

        Args:
            left, right: (H, W) uint8 rectified, pre-processed images.

        Returns:
            The filtered disparity and the WLS confidence (both (H, W)).
        """
        shape = left.shape
        pad = self._pad
        left, right = self._prepare(left, right)
        raw_left = self.left.compute(left, right)
        if self.right is not None:
            raw_right = self._match_right(left, right)
            filtered = self.wls.filter(raw_left, left, disparity_map_right=raw_right)[:, pad:]
            confidence = self.wls.getConfidenceMap()[:, pad:].astype(np.float32) / 255.0
        else:
            confidence = self._own_confidence(raw_left)
            filtered = self._smooth(raw_left, left, confidence)[:, pad:]
            confidence = confidence[:, pad:]
        raw_left = raw_left[:, pad:]
        disparity = _to_float(filtered, self._matching.min_disparity)
        # SGBM searches no farther than min + num disparities, and a weighted mean of its values
        # cannot exceed them: beyond is the filter's overflow (32767 / 16 px, seen at the left
        # edge and elsewhere), and the raw match stands there
        with np.errstate(invalid="ignore"):
            overflow = disparity >= self._matching.min_disparity + self._matching.num_disparities
        disparity[overflow] = _to_float(raw_left[overflow], self._matching.min_disparity)
        disparity[_unmatched(raw_left, self._matching.min_disparity)] = np.nan
        return Disparity(
            disparity_px=self._up(disparity, shape, disparity=True),
            confidence=self._up(np.clip(confidence, 0.0, 1.0), shape, disparity=False),
        )

    def _own_confidence(self, raw_left: np.ndarray) -> np.ndarray:
        """The WLS filter's confidence from the left disparity alone, with SGBM's own left-right check.

        OpenCV's filter scores a pixel by its disparity's spread round it (``1 - 0.001 x`` the
        variance in (1/16 px)^2 over a (2r + 1)^2 window: zero at a depth edge) and by the
        two views' agreement; here SGBM's own check (``disp12MaxDiff``) has already marked the
        pixels whose views disagree invalid, and they get no confidence.
        """
        window = (2 * self._radius + 1, 2 * self._radius + 1)
        values = raw_left.astype(np.float32)
        mean = cv2.boxFilter(values, cv2.CV_32F, window)
        variance = cv2.sqrBoxFilter(values, cv2.CV_32F, window) - mean * mean
        confidence = np.maximum(1.0 - 0.001 * variance, 0.0)
        confidence[_unmatched(raw_left, self._matching.min_disparity)] = 0.0
        return confidence

    def _smooth(self, raw_left: np.ndarray, guide: np.ndarray, confidence: np.ndarray) -> np.ndarray:
        """The WLS filter's confidence-weighted fast global smoother, as it runs with a right view."""
        smoother = cv2.ximgproc.createFastGlobalSmootherFilter(
            guide, self.config.wls_lambda, self.config.wls_sigma_color
        )
        weighted = smoother.filter(raw_left.astype(np.float32) * confidence)
        weights = smoother.filter(confidence)
        return (weighted / (weights + 1e-43)).astype(np.int16)

    def _match_right(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        """The right view's fixed-point disparity at the left's size, matched at 1/``right_scale``.

        Scaled back by nearest neighbour: SGBM's invalid mark, (minDisparity - 1) * 16, of the
        coarse right matcher scales to the full one's.
        """
        if self.right_scale == 1:
            return self.right.compute(right, left)
        h, w = left.shape
        size = (-(-w // self.right_scale), -(-h // self.right_scale))
        small = [cv2.resize(image, size, interpolation=cv2.INTER_AREA) for image in (right, left)]
        coarse = self.right.compute(*small)
        return cv2.resize(coarse, (w, h), interpolation=cv2.INTER_NEAREST) * np.int16(self.right_scale)

    def _prepare(self, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The pair as the matchers take it: checked, downscaled when configured, padded on the left."""
        _check_pair(left, right)
        return tuple(_pad_left(self._down(img), self._pad) for img in (left, right))

    def _down(self, image: np.ndarray) -> np.ndarray:
        if self.scale == 1:
            return image
        h, w = image.shape
        return cv2.resize(image, (-(-w // self.scale), -(-h // self.scale)), interpolation=cv2.INTER_AREA)

    def _up(self, values: np.ndarray, shape: tuple[int, int], *, disparity: bool) -> np.ndarray:
        """Back to full resolution; nearest neighbour, so an invalid (NaN) pixel stays invalid."""
        if self.scale == 1:
            return values
        full = cv2.resize(values, (shape[1], shape[0]), interpolation=cv2.INTER_NEAREST)
        return full * np.float32(self.scale) if disparity else full


def _coarser(config: StereoConfig, scale: int, *, block_px: int | None = None) -> StereoConfig:
    """The matching of ``config`` at 1/``scale`` of its resolution: the disparity range shrinks with it.

    The block too (the same patch of the scene: 5 px at full resolution, 3 px at half), unless
    ``block_px`` is given.
    """
    if scale == 1:
        return config
    return replace(
        config,
        min_disparity=config.min_disparity // scale,
        num_disparities=16 * max(1, -(-config.num_disparities // (16 * scale))),
        block_size=block_px or max(3, config.block_size // scale | 1),
    )


def discontinuity_radius_px(config: StereoConfig) -> int:
    """Rows (full resolution) round a depth edge where the WLS filter's confidence is zero.

    The configured radius, or OpenCV's own choice, (block + 1) / 2 (3 px for a 5 px block), in
    the matched (downscaled) pixels.
    """
    radius = config.wls_discontinuity_radius_px
    if radius is None:
        radius = (config.block_size + 1) // 2
    return radius * config.downscale


def restore_rock_tops(
    disparity_px: np.ndarray, seed: np.ndarray, restorable: np.ndarray, *, rows: int, max_step_px: float = 1.0
) -> np.ndarray:
    """The restorable pixels that continue a seed's column upward, at most ``rows`` above it.

    The WLS filter zeroes its confidence round every depth edge, and a small rock's top is one:
    its top rows are matched but not trusted, and the rock measures short. A rock's face is near
    fronto-parallel, so its disparity changes far less than a pixel from row to row, while the
    ground seen over its top is pixels further: a pixel is restored while it steps at most
    ``max_step_px`` from the one below it.

    Args:
        disparity_px: (H, W) float disparity, NaN where invalid.
        seed: (H, W) bool, the trusted obstacle pixels.
        restorable: (H, W) bool, the pixels that may be restored (matched, not trusted).

    Returns:
        (H, W) bool, the restored pixels (none of ``seed``).
    """
    if not disparity_px.shape == seed.shape == restorable.shape:
        raise ValueError(
            f"disparity_px, seed and restorable must be alike, got {disparity_px.shape}, "
            f"{seed.shape}, {restorable.shape}"
        )
    candidate = restorable & ~seed
    steps = np.zeros(seed.shape, bool)
    steps[:-1] = np.abs(disparity_px[:-1] - disparity_px[1:]) <= max_step_px  # NaN: no step
    candidate &= steps
    reached = seed.copy()
    restored = np.zeros(seed.shape, bool)
    for _ in range(rows):
        above = np.zeros(seed.shape, bool)
        above[:-1] = reached[1:]
        reached = above & candidate & ~restored
        if not reached.any():
            break
        restored |= reached
    return restored


def texture_strength(gray: np.ndarray, *, window_px: int) -> np.ndarray:
    """(H, W) float32 RMS of the horizontal gradient in a window, grey levels a pixel.

    The disparity is a shift along the rows, so only the horizontal gradient tells it; a
    horizontal edge (a skyline) or a flat patch (black sky, a shadow) does not. Measure it on
    the image as the camera gave it: CLAHE amplifies sensor noise until it looks like texture.

    Args:
        gray: (H, W) uint8.
    """
    if gray.ndim != 2:
        raise ValueError(f"gray must be (H, W), got {gray.shape}")
    gradient = cv2.Sobel(gray, cv2.CV_32F, 1, 0, ksize=3) / 8.0
    return np.sqrt(cv2.boxFilter(gradient * gradient, -1, (window_px, window_px)))


# Immerkaer's noise estimate: this kernel cancels any plane and mostly cancels smooth texture; on
# white noise of sigma its response has standard deviation 6 sigma (the root of its squares' sum)
_NOISE_KERNEL = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], np.float32)
# the horizontal gradient of texture_strength (Sobel / 8) of white noise: sigma sqrt(12) / 8
NOISE_GRADIENT_PER_SIGMA = float(np.sqrt(12.0) / 8.0)


def noise_sigma_dn(gray: np.ndarray) -> float:
    """The image's sensor noise, grey levels (one sigma), from the median of Immerkaer's response.

    The median of |response| of Gaussian noise is 0.6745 of its sigma (6 sigma): texture the
    kernel does not cancel can only raise the estimate, so a gate built on it errs strict.
    """
    if gray.size == 0:
        return 0.0
    response = cv2.filter2D(gray.astype(np.float32), -1, _NOISE_KERNEL, borderType=cv2.BORDER_REFLECT)
    return float(np.median(np.abs(response[::2, ::2]))) / (0.6745 * 6.0)  # every 4th value: as good a median


def texture_gate(noise_sigma: float, min_snr: float) -> float:
    """The texture_strength a pixel needs for a texture-to-noise ratio of ``min_snr``.

    The measured RMS gradient is the texture's and the noise's in quadrature: strength^2 =
    texture^2 + noise_gradient^2, so texture / noise_gradient >= snr needs
    strength >= noise_gradient sqrt(1 + snr^2).
    """
    return NOISE_GRADIENT_PER_SIGMA * noise_sigma * float(np.sqrt(1.0 + min_snr * min_snr))


def faint_min_disparity_px(config: StereoConfig, focal_baseline: float) -> float:
    """The disparity from which faint texture counts (``stereo.faint_texture_range_m``; inf: off)."""
    return focal_baseline / config.faint_texture_range_m if config.faint_texture_range_m > 0 else float("inf")


def textured_mask(strength: np.ndarray, *, min_gradient: float, margin_px: int) -> np.ndarray:
    """Where the matcher can measure a disparity: ``strength`` at least ``min_gradient``.

    Eroded by ``margin_px``: a block straddling a textureless region takes the textured side's
    disparity (foreground fattening, the halo round rocks against the sky).

    Returns:
        (H, W) bool.
    """
    mask = (strength >= min_gradient).astype(np.uint8)
    if margin_px > 0:
        kernel = np.ones((2 * margin_px + 1, 2 * margin_px + 1), np.uint8)
        mask = cv2.erode(mask, kernel, borderType=cv2.BORDER_REPLICATE)
    return mask.astype(bool)


def _pad_left(image: np.ndarray, pad: int) -> np.ndarray:
    return cv2.copyMakeBorder(image, 0, 0, pad, 0, cv2.BORDER_CONSTANT, value=0)


def _check_pair(left: np.ndarray, right: np.ndarray) -> None:
    if left.ndim != 2 or left.dtype != np.uint8:
        raise ValueError(f"left must be (H, W) uint8, got shape {left.shape} {left.dtype}")
    if right.shape != left.shape or right.dtype != np.uint8:
        raise ValueError(f"right must match left {left.shape} uint8, got {right.shape} {right.dtype}")


def _unmatched(fixed_point: np.ndarray, min_disparity: int) -> np.ndarray:
    """Where SGBM found no match: it marks them (minDisparity - 1) * 16."""
    return fixed_point < min_disparity * 16


def _to_float(fixed_point: np.ndarray, min_disparity: int) -> np.ndarray:
    disparity = fixed_point.astype(np.float32) / 16.0
    disparity[_unmatched(fixed_point, min_disparity)] = np.nan
    return disparity


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class StereoMatch:
    """The stereo stage's result over the whole rectified frame.

    disparity: NaN outside the ROI and where the camera's image has too little texture to match.
    obstacle_textured: (H, W) bool, the pixels textured enough to be an obstacle's.
    matched_share: share of the ROI below the horizon holding a disparity.
    ground_disparity_px: (H, W) float32, the matcher's disparity wherever the texture stands above
        this frame's own sensor noise (``stereo.min_texture_snr``): what may say the ground was seen.
    noise_sigma_dn: the frame's sensor noise, grey levels.
    """

    disparity: Disparity
    obstacle_textured: np.ndarray
    matched_share: float
    ground_disparity_px: np.ndarray
    noise_sigma_dn: float


def match_stereo(
    rect_left: np.ndarray,
    rect_right: np.ndarray,
    raw_left: np.ndarray,
    roi: Roi,
    matcher,
    *,
    crop_before_matching: bool,
    faint_min_disparity_px: float = float("inf"),
    config: StereoConfig,
) -> StereoMatch:
    """Match a rectified pair inside its ROI and drop the untextured pixels' disparities.

    Args:
        rect_left, rect_right: (H, W) uint8 rectified, pre-processed pair.
        raw_left: (H, W) uint8 the rectified left image before pre-processing: texture is judged
            on the camera's own image (CLAHE makes sensor noise look like texture).
        matcher: Anything with ``compute(left, right) -> Disparity`` (SGBM + WLS by default).
        crop_before_matching: Match the ROI's rows only (``roi.crop_before_matching``), or the
            whole pair and cut them afterwards.
        faint_min_disparity_px: From this disparity on (``stereo.faint_texture_range_m`` and
            nearer), a match on texture at ``min_texture_snr`` of the frame's noise is kept for
            the ground and the obstacles alike; farther, the fixed grey-level gates decide.
    """
    top, bottom, left, right = roi.top, roi.bottom, roi.left, roi.right
    if crop_before_matching:
        crop = matcher.compute(rect_left[top:bottom], rect_right[top:bottom])
    else:  # the whole pair matched, the ROI's rows cut afterwards (the speed option's baseline)
        full = matcher.compute(rect_left, rect_right)
        crop = Disparity(disparity_px=full.disparity_px[top:bottom], confidence=full.confidence[top:bottom])
    h, w = rect_left.shape
    disparity_px = np.full((h, w), np.nan, np.float32)
    confidence = np.zeros((h, w), np.float32)
    disparity_px[top:bottom, left:right] = crop.disparity_px[:, left:right]
    strength = np.zeros((h, w), np.float32)
    strength[top:bottom] = texture_strength(raw_left[top:bottom], window_px=config.texture_window_px)
    margin = config.block_size // 2 + 1
    # texture is judged against this frame's own sensor noise: everywhere for the corridor's
    # evidence, near enough for the detector's points too (far off, the fixed grey-level gates)
    noise = noise_sigma_dn(raw_left[roi.horizon_row : bottom, left:right])
    ground_disparity_px = disparity_px.copy()
    gate = texture_gate(noise, config.min_texture_snr)
    ground_disparity_px[~textured_mask(strength, min_gradient=gate, margin_px=margin)] = np.nan
    disparity_px[~textured_mask(strength, min_gradient=config.min_gradient, margin_px=margin)] = np.nan
    obstacle_textured = textured_mask(strength, min_gradient=config.obstacle_min_gradient, margin_px=margin)
    with np.errstate(invalid="ignore"):
        faint_near = ground_disparity_px >= faint_min_disparity_px  # NaN: not near
    disparity_px[faint_near] = ground_disparity_px[faint_near]
    obstacle_textured |= faint_near
    confidence[top:bottom, left:right] = crop.confidence[:, left:right]
    below = disparity_px[roi.horizon_row : bottom, left:right]
    return StereoMatch(
        disparity=Disparity(disparity_px=disparity_px, confidence=confidence),
        obstacle_textured=obstacle_textured,
        matched_share=float(np.isfinite(below).mean()) if below.size else 0.0,
        ground_disparity_px=ground_disparity_px,
        noise_sigma_dn=noise,
    )
