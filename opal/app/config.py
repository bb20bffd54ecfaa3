"""The root configuration: every package's sections under one validated tree.

``load_config(path, overrides)`` reads YAML with safe types only, bounded (``opal.safe_io``), applies
``section.key=value`` overrides (the CLI's ``--set``), and builds frozen dataclasses; any
unknown key or bad value raises :class:`~opal.config.ConfigError` naming the key and the file.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mapping.config import MapConfig, OdometryConfig, ZonesConfig
from opal.bag.config import BagConfig
from opal.config import (
    CameraConfig,
    ClassifyConfig,
    ClusterConfig,
    CorridorConfig,
    GroundConfig,
    LimitsConfig,
    PreprocessConfig,
    RoiConfig,
    StereoConfig,
    StereoErrorConfig,
    VisualTurnConfig,
)
from opal.config_loader import ConfigError, build_section, dump_section
from opal.safe_io import loads_yaml, read_file
from opal.status import InputError
from opal.synth.config import SynthConfig
from tracking.config import TrackerConfig

DEFAULT_CONFIG_PATH = Path(__file__).resolve().parents[2] / "configs" / "default.yaml"


@dataclass(frozen=True, slots=True, kw_only=True)
class LabelConfig:
    """``opal label``: how CSRT carries the hand-placed boxes through a clip."""

    # CSRT's own confidence test (peak-to-sidelobe ratio; OpenCV's default): update() fails below
    # it and the box is lost. (getTrackingScore() is -1 for CSRT in OpenCV 5.1: no other score.)
    psr_threshold: float = 0.035
    min_inside_fraction: float = 0.6  # less of the box inside the image: it left the view

    def __post_init__(self) -> None:
        if not 0 < self.min_inside_fraction <= 1:
            raise ValueError(f"min_inside_fraction: must be in (0, 1], got {self.min_inside_fraction}")
        if self.psr_threshold < 0:
            raise ValueError(f"psr_threshold: must be >= 0, got {self.psr_threshold}")


@dataclass(frozen=True, slots=True, kw_only=True)
class ServeConfig:
    """``opal serve``: the socket service for the rover's master program (protocol in the README)."""

    host: str = "127.0.0.1"  # loopback: the master program runs on the same computer
    port: int = 7460
    max_message_bytes: int = 8 * 1024 * 1024  # header + payload; two raw 640x480 BGR images are 1.8 MB
    max_header_bytes: int = 1024 * 1024  # the JSON header (odometry and IMU rows included)
    read_timeout_s: float = 5.0  # a message must be whole within this of its first byte (and a reply sent)
    idle_timeout_s: float = 600.0  # a client silent this long is disconnected (0: never)
    # the memory is saved after every this many frames, before the reply goes out: the master
    # program cannot send a frame again, so every frame answered must survive a kill (a save is
    # 6-28 ms here for 0-20 rocks, 63-113 ms for the map's 256: benchmarks/RESULTS.md)
    checkpoint_every_frames: int = 1

    def __post_init__(self) -> None:
        if not 0 <= self.port <= 65535:
            raise ValueError(f"port: must be 0-65535, got {self.port}")
        if not 0 < self.max_header_bytes <= self.max_message_bytes:
            raise ValueError("max_header_bytes: must be > 0 and at most max_message_bytes")
        if not self.read_timeout_s > 0:
            raise ValueError(f"read_timeout_s: must be > 0, got {self.read_timeout_s}")
        if self.idle_timeout_s < 0:
            raise ValueError(f"idle_timeout_s: must be >= 0, got {self.idle_timeout_s}")
        if self.checkpoint_every_frames < 1:
            raise ValueError(f"checkpoint_every_frames: must be >= 1, got {self.checkpoint_every_frames}")


@dataclass(frozen=True, slots=True, kw_only=True)
class VideoConfig:
    """``annotated.mp4`` (opal reconstruct, demo): H.264 that browsers play, at a rate to follow.

    The video plays at the clip's own rate held within [min_fps, max_fps]: a rover photo
    every 5 cm is one frame a second, too slow to watch (42 frames, 42 s), and a 30 fps video
    is too fast to read a frame's banner; half a second a frame (2 fps) is enough to read the
    zone and the closest distance, and from 10 fps on the walk looks continuous.
    """

    min_fps: float = 2.0
    max_fps: float = 10.0
    crf: int = 20  # x264 quality (0 lossless, 23 its default): 20 keeps the 1-px boxes and small text sharp

    def __post_init__(self) -> None:
        if not 0 < self.min_fps <= self.max_fps <= 120:
            raise ValueError(f"min_fps: must satisfy 0 < min_fps <= max_fps <= 120, got {self.min_fps}, {self.max_fps}")
        if not 0 <= self.crf <= 51:
            raise ValueError(f"crf: must be 0-51 (x264), got {self.crf}")

    def playback_fps(self, clip_fps: float) -> float:
        """The rate the video plays at, for a clip recorded at ``clip_fps``."""
        return min(max(clip_fps, self.min_fps), self.max_fps)


@dataclass(frozen=True, slots=True, kw_only=True)
class Config:
    """Every tunable of the system, one section per stage or package."""

    camera: CameraConfig = field(default_factory=CameraConfig)
    preprocess: PreprocessConfig = field(default_factory=PreprocessConfig)
    roi: RoiConfig = field(default_factory=RoiConfig)
    stereo: StereoConfig = field(default_factory=StereoConfig)
    ground: GroundConfig = field(default_factory=GroundConfig)
    cluster: ClusterConfig = field(default_factory=ClusterConfig)
    stereo_error: StereoErrorConfig = field(default_factory=StereoErrorConfig)
    classify: ClassifyConfig = field(default_factory=ClassifyConfig)
    corridor: CorridorConfig = field(default_factory=CorridorConfig)
    visual_turn: VisualTurnConfig = field(default_factory=VisualTurnConfig)
    tracking: TrackerConfig = field(default_factory=TrackerConfig)
    odometry: OdometryConfig = field(default_factory=OdometryConfig)
    map: MapConfig = field(default_factory=MapConfig)
    zones: ZonesConfig = field(default_factory=ZonesConfig)
    synth: SynthConfig = field(default_factory=SynthConfig)
    serve: ServeConfig = field(default_factory=ServeConfig)
    label: LabelConfig = field(default_factory=LabelConfig)
    bag: BagConfig = field(default_factory=BagConfig)
    video: VideoConfig = field(default_factory=VideoConfig)
    limits: LimitsConfig = field(default_factory=LimitsConfig)

    def detector_settings(self):
        """The sections the per-frame detector uses, as its ``DetectorSettings``."""
        from opal.detector import DetectorSettings

        return DetectorSettings(
            preprocess=self.preprocess,
            roi=self.roi,
            stereo=self.stereo,
            ground=self.ground,
            cluster=self.cluster,
            classify=self.classify,
            corridor=self.corridor,
            stereo_error=self.stereo_error,
        )


def parse_override(text: str) -> tuple[str, str, Any]:
    """Split ``section.key=value`` into its parts; the value is parsed as YAML.

    Raises:
        ConfigError: When the text is not of that form.
    """
    key, sep, raw = text.partition("=")
    section, dot, name = key.strip().partition(".")
    if not sep or not dot or not section or not name:
        raise ConfigError(f"--set {text!r}: expected section.key=value, e.g. stereo.block_size=7")
    limits = LimitsConfig()
    try:
        value = (
            loads_yaml(raw, source="--set", max_depth=limits.max_nesting, max_nodes=limits.max_yaml_nodes)
            if raw.strip()
            else ""
        )
    except InputError:
        value = raw
    return section, name.strip(), value


def build_config(data: dict[str, Any], overrides: Sequence[str] = (), *, source: str) -> Config:
    """Build the root config from parsed YAML data plus ``--set`` overrides.

    Args:
        data: The YAML document as a mapping of sections.
        overrides: ``section.key=value`` strings applied on top, in order.
        source: Where ``data`` came from, named in error messages.

    Raises:
        ConfigError: Naming ``section.key`` and ``source``.
    """
    sections = {f.name: f for f in dataclasses.fields(Config)}
    if overrides:  # validate the file alone first, so an error names the right culprit
        build_config(data, (), source=source)
        source = f"--set {' '.join(overrides)} over {source}"
    merged: dict[str, dict[str, Any]] = {}
    for name, body in data.items():
        if name not in sections:
            raise ConfigError(f"{name}: unknown section (known: {', '.join(sections)}) ({source})")
        if body is None:
            body = {}
        if not isinstance(body, dict):
            raise ConfigError(f"{name}: must be a mapping of keys, got {body!r} ({source})")
        merged[name] = dict(body)
    for text in overrides:
        section, key, value = parse_override(text)
        if section not in sections:
            raise ConfigError(f"{section}: unknown section (known: {', '.join(sections)}) (--set {text})")
        merged.setdefault(section, {})[key] = value
    built = {}
    for name, body in merged.items():
        section_type = sections[name].default_factory  # type: ignore[misc]
        try:
            built[name] = build_section(section_type, body, where=name)
        except ConfigError as exc:
            raise ConfigError(f"{exc} ({source})") from None
    return Config(**built)


def load_config(path: str | Path | None = None, overrides: Sequence[str] = ()) -> Config:
    """Load a YAML config (the default one when ``path`` is None) and apply overrides.

    Args:
        path: A YAML file of sections; None for ``configs/default.yaml`` (or the built-in
            defaults where that file is not installed).
        overrides: ``section.key=value`` strings, as given to ``--set``.

    Raises:
        ConfigError: On a missing or unparsable file, an unknown key or a bad value.
    """
    if path is None and not DEFAULT_CONFIG_PATH.is_file():
        return build_config({}, overrides, source="built-in defaults")
    path = Path(path) if path is not None else DEFAULT_CONFIG_PATH
    limits = LimitsConfig()  # the file's own limits cannot bound the reading of it: the defaults do
    try:
        text = read_file(
            path,
            max_bytes=limits.max_yaml_bytes,
            limit="limits.max_yaml_bytes",
            missing="cannot read the config file (no such file)",
        )
        data = loads_yaml(text, source=path, max_depth=limits.max_nesting, max_nodes=limits.max_yaml_nodes)
    except InputError as exc:
        raise ConfigError(str(exc)) from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: must be a mapping of sections, got {type(data).__name__}")
    return build_config(data, overrides, source=str(path))


def dump_config(config: Config) -> dict[str, Any]:
    """Return the config as plain data, as it would be written to YAML."""
    return dump_section(config)
