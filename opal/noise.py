"""The camera's noise, estimated per frame, and texture measured against it.

A texture gate in grey levels decides whether a rock exists by one renderer's brightness: a
rock in shade, or a dark rock on bright ground, has little gradient in grey levels but a
clean disparity all the same. What decides whether a block can be matched is the texture's
strength against the sensor's noise, so both are measured on the frame itself.

Sensor noise grows with the signal (shot noise): its variance is modelled as
``read_variance + shot_gain * grey`` (the noise level function of a linear sensor read out in
grey levels), fitted per frame in bins of brightness. The estimator is Immerkaer's: the image
filtered with the difference of two Laplacians, whose response to smooth shading is zero and
to white noise of sigma is 6 sigma (the kernel's norm); its mean magnitude is sqrt(2 / pi) of
that. The image is cut into tiles, and in each brightness bin the least textured tiles give the
noise (texture only adds to a tile's response).

Reference: J. Immerkaer, "Fast noise variance estimation", CVIU 64 (1996).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

# The difference of Laplacians (Immerkaer): zero on any linear ramp; 6 sigma on white noise.
_KERNEL = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], np.float32)
_KERNEL_NORM = 6.0
# the mean of |N(0, 1)| is sqrt(2 / pi)
_HALF_NORMAL_MEAN = float(np.sqrt(2.0 / np.pi))
# Sobel x / 8 (opal.stereo.texture_strength's gradient) of white noise has this std per sigma:
# its weights are +-(1, 2, 1) / 8 on two columns, sqrt(12) / 8
SOBEL_NOISE_GAIN = float(np.sqrt(12.0) / 8.0)
_BINS = 16  # brightness bins of 16 grey levels
_TILE_PX = 32  # a tile's mean magnitude is of 1024 pixels: 2.4% of relative spread
_MIN_BIN_TILES = 8  # a bin needs this many unclipped tiles to be fitted
_WEAK_TILE_QUANTILE = 0.1  # the least textured tenth of a bin's tiles
# the tenth-lowest of a bin's tiles lies 1.28 spreads (3%) under their mean on pure noise
_WEAK_TILE_BIAS = 1.0 / (1.0 - 1.28 * 0.755 / _TILE_PX)
# the quantisation of an 8-bit image alone is 1/sqrt(12) grey levels: no sensor reads less
_MIN_VARIANCE = 1.0 / 12.0


@dataclass(frozen=True, slots=True, kw_only=True)
class NoiseModel:
    """The noise level function of one image: variance = read_variance + shot_gain * grey.

    read_variance: grey levels squared at black; shot_gain: grey levels squared per grey level.
    """

    read_variance: float
    shot_gain: float

    def __post_init__(self) -> None:
        if not (np.isfinite(self.read_variance) and np.isfinite(self.shot_gain)):
            raise ValueError(f"noise model must be finite, got {self.read_variance}, {self.shot_gain}")
        if self.read_variance <= 0 or self.shot_gain < 0:
            raise ValueError(f"read_variance must be > 0 and shot_gain >= 0, got {self.read_variance}, "
                             f"{self.shot_gain}")

    def sigma(self, grey: np.ndarray | float) -> np.ndarray:
        """Noise standard deviation (grey levels) at brightness ``grey`` (any shape)."""
        return np.sqrt(self.read_variance + self.shot_gain * np.maximum(np.asarray(grey, np.float32), 0.0))

    @property
    def sigma_mid(self) -> float:
        """The noise at mid-grey (128), for messages and reports."""
        return float(self.sigma(128.0))


def estimate_noise(gray: np.ndarray) -> NoiseModel:
    """Fit the noise level function of an 8-bit image.

    The image is cut into tiles of ``_TILE_PX``; each tile's noise is the mean magnitude of its
    filtered pixels, and in each brightness bin the least textured tiles (the
    ``_WEAK_TILE_QUANTILE`` of them) give the noise: texture only adds to a tile's response,
    and every brightness has its smooth patches (sky, shade, smooth regolith) somewhere.
    Tiles touching black or white (clipping removes noise) are left out.

    Args:
        gray: (H, W) uint8.

    Returns:
        The fitted model; a flat one (shot_gain 0) when fewer than two brightness bins hold
        enough tiles.
    """
    if gray.ndim != 2 or gray.dtype != np.uint8:
        raise ValueError(f"gray must be (H, W) uint8, got {gray.shape} {gray.dtype}")
    t = _TILE_PX
    h, w = (gray.shape[0] - 2) // t * t, (gray.shape[1] - 2) // t * t
    if h < t or w < t:
        raise ValueError(f"gray must be at least {t + 2} x {t + 2}, got {gray.shape}")
    image = gray.astype(np.float32)
    response = np.abs(cv2.filter2D(image, -1, _KERNEL))[1:1 + h, 1:1 + w]

    def tiles(a: np.ndarray) -> np.ndarray:  # (H, W) -> (tiles, t * t)
        return a.reshape(h // t, t, w // t, t).swapaxes(1, 2).reshape(-1, t * t)

    level = tiles(response).mean(axis=1) / (_KERNEL_NORM * _HALF_NORMAL_MEAN)
    patch = tiles(gray[1:1 + h, 1:1 + w])
    brightness = patch.mean(axis=1)
    unclipped = (patch.min(axis=1) > 0) & (patch.max(axis=1) < 255)
    bins = np.minimum((brightness * (_BINS / 256.0)).astype(np.int64), _BINS - 1)
    greys, variances, weights = [], [], []
    for b in range(_BINS):
        chosen = unclipped & (bins == b)
        n = int(chosen.sum())
        if n < _MIN_BIN_TILES:
            continue
        k = int(_WEAK_TILE_QUANTILE * (n - 1))
        sigma = _WEAK_TILE_BIAS * float(np.partition(level[chosen], k)[k])
        greys.append(float(brightness[chosen].mean()))
        variances.append(sigma * sigma)
        weights.append(float(n))
    if not variances:
        return NoiseModel(read_variance=_MIN_VARIANCE, shot_gain=0.0)
    greys, variances, weights = (np.asarray(a) for a in (greys, variances, weights))
    if greys.size < 2 or np.ptp(greys) < 32.0:
        variance = float(np.average(variances, weights=weights))
        return NoiseModel(read_variance=max(variance, _MIN_VARIANCE), shot_gain=0.0)
    # weighted least squares of variance = a + b grey, then a and b kept physical (>= the
    # quantisation floor, >= 0), the other refitted when one is clamped
    A = np.stack([np.ones_like(greys), greys], axis=1) * np.sqrt(weights)[:, None]
    a, b = np.linalg.lstsq(A, variances * np.sqrt(weights), rcond=None)[0]
    if b < 0:
        a, b = float(np.average(variances, weights=weights)), 0.0
    if a < _MIN_VARIANCE:
        a = _MIN_VARIANCE
        b = max(float(np.sum(weights * greys * (variances - a)) / np.sum(weights * greys * greys)), 0.0)
    return NoiseModel(read_variance=float(a), shot_gain=float(b))


def texture_snr(strength: np.ndarray, brightness: np.ndarray, noise: NoiseModel) -> np.ndarray:
    """The texture's signal-to-noise ratio along the rows, per pixel.

    ``strength`` (opal.stereo.texture_strength: the window's RMS horizontal gradient) holds
    the noise's own gradient as well; what is left of its energy above the noise's is the
    scene's texture, compared with the noise's gradient:
    ``sqrt(max(strength^2 - g_n^2, 0)) / g_n``, g_n = SOBEL_NOISE_GAIN * sigma(brightness).

    Args:
        strength: (H, W) float32 RMS gradient, grey levels a pixel.
        brightness: (H, W) the local mean grey level (same window).
        noise: The frame's noise model.

    Returns:
        (H, W) float32, dimensionless (0: no texture above the noise).
    """
    if strength.shape != brightness.shape:
        raise ValueError(f"strength and brightness must be alike, got {strength.shape} and {brightness.shape}")
    noise_gradient = SOBEL_NOISE_GAIN * noise.sigma(brightness)
    excess = np.maximum(strength * strength - noise_gradient * noise_gradient, 0.0)
    return (np.sqrt(excess) / noise_gradient).astype(np.float32)


def clipped_share(image: np.ndarray, *, window_px: int) -> np.ndarray:
    """The share of a window's pixels at the sensor's floor (0) or ceiling (255), per pixel.

    Where the signal sits at a clip level, the noise's distribution is cut (a black sky rounds
    to 0-3 grey levels) and the noise model of the unclipped sensor no longer describes it:
    what gradient is left there is the clip's noise, not the scene's texture.

    Args:
        image: (H, W) uint8, the camera's own pixels.
        window_px: The window's side, pixels (the texture window's).

    Returns:
        (H, W) float32 in [0, 1].
    """
    at_clip = ((image == 0) | (image == 255)).astype(np.float32)
    return cv2.blur(at_clip, (window_px, window_px))
