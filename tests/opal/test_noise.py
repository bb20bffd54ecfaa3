"""The per-frame noise model and the texture's signal-to-noise ratio (opal.noise)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from opal.config import StereoConfig
from opal.noise import NoiseModel, estimate_noise, texture_snr
from opal.stereo import texture_strength, textured_mask

H, W = 480, 640


def _ramp() -> np.ndarray:
    """A smooth brightness ramp from 30 to 230 grey levels across the image."""
    return 30.0 + 200.0 * np.linspace(0.0, 1.0, W)[None, :] * np.ones((H, 1))


def _expose(signal: np.ndarray, read_variance: float, shot_gain: float, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    noisy = signal + rng.normal(size=signal.shape) * np.sqrt(read_variance + shot_gain * signal)
    return np.clip(np.rint(noisy), 0, 255).astype(np.uint8)


@pytest.mark.parametrize("read_variance", [2.25, 4.0, 9.0])
def test_estimate_noise_pure_gaussian_noise_within_10_percent(read_variance):
    model = estimate_noise(_expose(_ramp(), read_variance, 0.0))
    assert isinstance(model, NoiseModel)
    assert model.sigma_mid == pytest.approx(np.sqrt(read_variance), rel=0.1)


def test_estimate_noise_recovers_shot_noise_growing_with_brightness():
    model = estimate_noise(_expose(_ramp(), 2.25, 0.05, seed=1))
    for grey in (50.0, 200.0):
        assert float(model.sigma(grey)) == pytest.approx(np.sqrt(2.25 + 0.05 * grey), rel=0.15)
    assert float(model.sigma(200.0)) > float(model.sigma(50.0))


def test_estimate_noise_ignores_texture_where_smooth_patches_exist():
    # a scene of textured tiles and smooth tiles at every brightness: texture adds to a tile's
    # filtered response, so the smooth ones give the noise
    rng = np.random.default_rng(2)
    texture = cv2.GaussianBlur(rng.normal(0.0, 25.0, (H, W)), (0, 0), 1.0)
    checker = np.add.outer(np.arange(H) // 32, np.arange(W) // 32) % 2 == 0
    signal = _ramp() + np.where(checker, texture, 0.0)
    model = estimate_noise(_expose(np.clip(signal, 0, 255), 4.0, 0.0, seed=3))
    assert model.sigma_mid == pytest.approx(2.0, rel=0.2)


def test_estimate_noise_noiseless_image_keeps_the_quantisation_floor():
    model = estimate_noise(np.rint(_ramp()).astype(np.uint8))
    assert model.read_variance == pytest.approx(1.0 / 12.0)
    assert model.shot_gain == 0.0


def test_estimate_noise_rejects_float_and_tiny_images():
    with pytest.raises(ValueError, match="must be \\(H, W\\) uint8"):
        estimate_noise(np.zeros((H, W), np.float32))
    with pytest.raises(ValueError, match="at least"):
        estimate_noise(np.zeros((10, 10), np.uint8))


def test_noise_model_rejects_non_physical_values():
    with pytest.raises(ValueError, match="read_variance must be > 0"):
        NoiseModel(read_variance=0.0, shot_gain=0.1)
    with pytest.raises(ValueError, match="finite"):
        NoiseModel(read_variance=float("nan"), shot_gain=0.0)


def test_texture_snr_pure_noise_rarely_passes_the_texture_gate():
    image = _expose(np.full((H, W), 120.0), 4.0, 0.0, seed=4)
    config = StereoConfig()
    window = config.texture_window_px
    snr = texture_snr(texture_strength(image, window_px=window), cv2.blur(image, (window, window)),
                      estimate_noise(image))
    assert snr.dtype == np.float32 and snr.shape == (H, W)
    # min_texture_snr 0.7 in 15 x 15: the window's gradient energy is chi-square of about 80
    # degrees of freedom, above 1.4 times its mean (snr 0.65) in 1% of the windows
    assert float((snr[10:-10, 10:-10] >= config.min_texture_snr).mean()) < 0.02


def test_texture_snr_dark_textured_face_passes_where_grey_levels_would_not():
    # a rock face in shade under a smooth sky: texture of 2.3 grey levels std at brightness 30,
    # 1 grey level of noise; its gradient is under the old gates (1.5 and 3 grey levels a pixel)
    # but well above its own noise
    rng = np.random.default_rng(5)
    scene = _ramp()
    scene[H // 2:] = 30.0 + cv2.GaussianBlur(rng.normal(0.0, 8.0, (H - H // 2, W)), (0, 0), 1.0)
    image = _expose(scene, 1.0, 0.0, seed=6)
    face = (slice(H // 2 + 20, H - 20), slice(20, W - 20))
    config = StereoConfig()
    window = config.texture_window_px
    strength = texture_strength(image, window_px=window)
    assert float(np.median(strength[face])) < 1.5
    snr = texture_snr(strength, cv2.blur(image, (window, window)), estimate_noise(image))
    assert float(textured_mask(snr, min_snr=config.min_texture_snr, margin_px=3)[face].mean()) > 0.9


def test_texture_snr_rejects_mismatched_shapes():
    with pytest.raises(ValueError, match="must be alike"):
        texture_snr(np.zeros((4, 4), np.float32), np.zeros((4, 5), np.float32),
                    NoiseModel(read_variance=1.0, shot_gain=0.0))
