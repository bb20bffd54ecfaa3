"""Typed, validated configuration: YAML sections become frozen dataclasses.

Each package defines the dataclasses of its own sections (this module holds the per-frame
detector's); ``opal.app.config`` composes them into the root config. Defaults live in the
dataclasses; ``configs/default.yaml`` states the same values for people to read and copy.

Validation happens twice, in one place each: the loader checks keys and types
(:func:`build_section`), each dataclass checks its ranges in ``__post_init__`` and raises
``ValueError("field: problem")``, which the loader turns into a :class:`ConfigError` naming
``section.field`` and the file.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal, TypeVar

T = TypeVar("T")


class ConfigError(ValueError):
    """A configuration value or key is wrong; the message names the key and the file."""


def require(condition: bool, message: str) -> None:
    """Raise ``ValueError(message)`` unless ``condition`` holds (for ``__post_init__`` checks)."""
    if not condition:
        raise ValueError(message)


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", None) or str(tp).replace("typing.", "")


def _convert(value: Any, tp: Any, key: str) -> Any:
    """Convert a YAML value to the annotated type ``tp`` or raise ConfigError naming ``key``."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        options = typing.get_args(tp)
        if value is None and type(None) in options:
            return None
        errors = []
        for option in options:
            if option is type(None):
                continue
            try:
                return _convert(value, option, key)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0] if len(errors) == 1 else f"{key}: bad value {value!r}")
    if origin is Literal:
        choices = typing.get_args(tp)
        if value not in choices:
            raise ConfigError(f"{key}: must be one of {list(choices)}, got {value!r}")
        return value
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{key}: must be a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(v, args[0], f"{key}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{key}: must be a list of {len(args)} values, got {value!r}")
        return tuple(_convert(v, a, f"{key}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        try:
            return tp(value)
        except ValueError:
            raise ConfigError(
                f"{key}: must be one of {[m.value for m in tp]}, got {value!r}"
            ) from None
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, Mapping):
            raise ConfigError(f"{key}: must be a mapping of keys, got {value!r}")
        return build_section(tp, value, where=key)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: must be true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key}: must be an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{key}: must be a number, got {value!r}")
        if not math.isfinite(value):
            raise ConfigError(f"{key}: must be finite, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key}: must be a string, got {value!r}")
        return value
    raise ConfigError(f"{key}: unsupported type {_type_name(tp)}")  # a bug in a section class


def build_section(cls: type[T], data: Mapping[str, Any], *, where: str) -> T:
    """Build the dataclass ``cls`` from a YAML mapping, rejecting unknown keys and bad values.

    Args:
        cls: A frozen dataclass whose fields all have defaults.
        data: The mapping read from YAML for this section (missing keys keep their defaults).
        where: The section's dotted name, used in error messages (``"stereo"``).

    Returns:
        The validated instance.

    Raises:
        ConfigError: On an unknown key, a value of the wrong type, or one out of range.
    """
    hints = typing.get_type_hints(cls)
    fields = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(data) - fields)
    if unknown:
        raise ConfigError(
            f"{where}.{unknown[0]}: unknown key (known: {', '.join(sorted(fields))})"
        )
    values = {name: _convert(v, hints[name], f"{where}.{name}") for name, v in data.items()}
    try:
        return cls(**values)
    except ValueError as exc:
        if isinstance(exc, ConfigError):
            raise
        raise ConfigError(f"{where}.{exc}") from None


def dump_section(section: Any) -> dict[str, Any]:
    """Return a dataclass as plain YAML-ready data (enums as values, tuples as lists)."""

    def plain(value: Any) -> Any:
        if dataclasses.is_dataclass(value):
            return {f.name: plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
        if isinstance(value, enum.Enum):
            return value.value
        if isinstance(value, tuple):
            return [plain(v) for v in value]
        return value

    return plain(section)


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
        require(
            self.image_height_px >= 48, f"image_height_px: must be >= 48, got {self.image_height_px}"
        )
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
    mode: SgbmMode = "HH"
    wls_lambda: float = 8000.0
    wls_sigma_color: float = 1.5
    wls_min_confidence: float = 0.5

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
        require(self.wls_lambda >= 0, "wls_lambda: must be >= 0")
        require(self.wls_sigma_color > 0, "wls_sigma_color: must be > 0")
        require(
            0 <= self.wls_min_confidence <= 1,
            f"wls_min_confidence: must be in [0, 1], got {self.wls_min_confidence}",
        )


@dataclass(frozen=True, slots=True, kw_only=True)
class StereoErrorConfig:
    """Stereo depth error sigma_z = k * z^2 / (f * b) (thesis eq. 7.3, k fitted)."""

    k_px: float = 4.08

    def __post_init__(self) -> None:
        require(self.k_px > 0, f"k_px: must be > 0, got {self.k_px}")


@dataclass(frozen=True, slots=True, kw_only=True)
class ClassifyConfig:
    """Obstacle classification and distance (thesis 6.8, 6.9; OPAL-FUN-03)."""

    obstacle_height_m: float = 0.030
    histogram_bin_m: float = 0.01
    histogram_min_points: int = 100

    def __post_init__(self) -> None:
        require(self.obstacle_height_m > 0, "obstacle_height_m: must be > 0")
        require(self.histogram_bin_m > 0, "histogram_bin_m: must be > 0")
        require(self.histogram_min_points >= 1, "histogram_min_points: must be >= 1")
