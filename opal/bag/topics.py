"""Which topics of a bag are the cameras, their CameraInfo, the IMU and the legs; pairing left and right by stamp."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from opal.bag.config import BagConfig
from opal.bag.messages import CAMERA_INFO, COMPRESSED_IMAGE, IMAGE_TYPES, IMU, JOINT_STATE
from opal.status import InputError


@dataclass(frozen=True, slots=True, kw_only=True)
class TopicSummary:
    """One topic of the bag, for ``opal inspect``."""

    name: str
    msgtype: str
    count: int
    rate_hz: float | None  # messages a second over the bag's span
    role: str  # what OPAL uses it as, "" when unused


@dataclass(frozen=True, slots=True, kw_only=True)
class TopicChoice:
    """The topics a bag is read from; None where the bag has none (and it was not named)."""

    left: str | None = None
    right: str | None = None
    stereo: str | None = None  # one side-by-side image topic instead of left and right
    left_info: str | None = None
    right_info: str | None = None
    imu: str | None = None
    legs: str | None = None

    def roles(self) -> dict[str, str]:
        """Topic -> what it is used as."""
        named = (
            ("left", "left images"),
            ("right", "right images"),
            ("stereo", "side-by-side images"),
            ("left_info", "left calibration"),
            ("right_info", "right calibration"),
            ("imu", "IMU"),
            ("legs", "legs (odometry)"),
        )
        return {getattr(self, name): role for name, role in named if getattr(self, name)}


def _choose_one(role: str, candidates: Sequence[str], where: Path, option: str) -> str | None:
    if len(candidates) > 1:
        raise InputError(where, f"several {role} topics ({', '.join(candidates)}): choose one with {option}")
    return candidates[0] if candidates else None


def _named(topic: str, types: Mapping[str, str], allowed: Sequence[str], where: Path, option: str) -> str:
    if topic not in types:
        raise InputError(where, f"{option} {topic}: no such topic (topics: {', '.join(sorted(types))})")
    if types[topic] not in allowed:
        raise InputError(where, f"{option} {topic}: is {types[topic]}, expected {' or '.join(allowed)}")
    return topic


def _camera_candidates(images: Sequence[str], types: Mapping[str, str], side: str) -> list[str]:
    """Image topics of one side.

    Image topics of one side: named ``side``; a compressed copy (X/compressed beside X) and
    processed images (when some are ``raw``: OPAL rectifies itself) left out.
    """
    found = [t for t in images if side in t.lower()]
    found = [t for t in found if not (types[t] == COMPRESSED_IMAGE and t.rsplit("/", 1)[0] in found)]
    raw = [t for t in found if "raw" in t.lower()]
    return raw or found


def _info_for(image_topic: str, infos: Sequence[str], side: str) -> str | None:
    """The CameraInfo beside an image topic.

    The CameraInfo beside an image topic: the one of the longest namespace the image's
    topic is in (``/stereo/left/camera_info`` for ``/stereo/left/image_raw``).
    """
    inside = [t for t in infos if image_topic.startswith(t.rsplit("/", 1)[0] + "/")]
    if inside:
        return max(inside, key=len)
    named = [t for t in infos if side in t.lower()]
    return named[0] if len(named) == 1 else None


def choose_topics(types: Mapping[str, str], config: BagConfig, *, where: Path) -> TopicChoice:
    """Choose the topics of the cameras, their calibration, the IMU and the legs.

    Args:
        types: Topic -> message type, as in the bag.
        config: Topics named there are taken as they are (and checked); the rest are found.
        where: The bag, for error messages.

    Raises:
        InputError: A named topic is missing or of the wrong type, no camera topics are found,
            or a role has several candidates (the message lists them and the option to choose).
    """
    images = sorted(t for t, kind in types.items() if kind in IMAGE_TYPES)
    infos = sorted(t for t, kind in types.items() if kind == CAMERA_INFO)
    left = right = stereo = None
    if config.stereo_topic:
        stereo = _named(config.stereo_topic, types, IMAGE_TYPES, where, "--stereo-topic")
    else:
        if config.left_topic:
            left = _named(config.left_topic, types, IMAGE_TYPES, where, "--left-topic")
        else:
            left = _choose_one("left image", _camera_candidates(images, types, "left"), where, "--left-topic")
        if config.right_topic:
            right = _named(config.right_topic, types, IMAGE_TYPES, where, "--right-topic")
        else:
            right = _choose_one("right image", _camera_candidates(images, types, "right"), where, "--right-topic")
        if left is None and right is None and len(images) == 1:
            stereo = images[0]  # one image topic, named for neither side: a side-by-side camera
        elif left is None or right is None:
            missing = "left" if left is None else "right"
            raise InputError(
                where,
                f"no {missing} image topic found (image topics: {', '.join(images) or 'none'}): "
                f"name it with --{missing}-topic, or --stereo-topic for a side-by-side one",
            )
        if left is not None and left == right:
            raise InputError(where, f"{left} is given as both the left and the right images")
    if stereo:
        left_info = _info_for(stereo, [t for t in infos if "right" not in t.lower()], "left")
        right_info = _info_for(stereo, [t for t in infos if "left" not in t.lower()], "right")
        if left_info == right_info:
            left_info = right_info = None  # one CameraInfo cannot describe a pair
    else:
        left_info, right_info = _info_for(left, infos, "left"), _info_for(right, infos, "right")
    imus = sorted(t for t, kind in types.items() if kind == IMU)
    imu = (
        _named(config.imu_topic, types, (IMU,), where, "--imu-topic")
        if config.imu_topic
        else _choose_one("IMU", imus, where, "--imu-topic")
    )
    joints = sorted(t for t, kind in types.items() if kind == JOINT_STATE)
    legs = (
        _named(config.legs_topic, types, (JOINT_STATE,), where, "--legs-topic")
        if config.legs_topic
        else _choose_one("JointState", joints, where, "--legs-topic")
    )
    return TopicChoice(
        left=left, right=right, stereo=stereo, left_info=left_info, right_info=right_info, imu=imu, legs=legs
    )


def pair_stamps(left_ns: np.ndarray, right_ns: np.ndarray, tolerance_ns: int) -> list[tuple[int | None, int | None]]:
    """Pair left and right images by header stamp.

    Pair left and right images by header stamp: each with the other side's nearest, when
    that one's nearest is it too and they are at most ``tolerance_ns`` apart.

    Args:
        left_ns, right_ns: (N,) and (M,) int64 stamps, each increasing.

    Returns:
        (left index or None, right index or None) for every image, in time order (a pair at the
        left's stamp); an image without a partner comes with None for the other side.
    """
    left_ns, right_ns = np.asarray(left_ns, np.int64), np.asarray(right_ns, np.int64)

    def nearest(of: np.ndarray, among: np.ndarray) -> np.ndarray:
        if among.size == 0:
            return np.full(of.size, -1)
        j = np.clip(np.searchsorted(among, of), 1, max(among.size - 1, 1))
        before = np.clip(j - 1, 0, among.size - 1)
        after = np.clip(j, 0, among.size - 1)
        return np.where(np.abs(of - among[before]) <= np.abs(among[after] - of), before, after)

    to_right, to_left = nearest(left_ns, right_ns), nearest(right_ns, left_ns)
    paired_right: set[int] = set()
    items: list[tuple[int, int | None, int | None]] = []
    for i, j in enumerate(to_right):
        if j >= 0 and to_left[j] == i and abs(int(left_ns[i]) - int(right_ns[j])) <= tolerance_ns:
            items.append((int(left_ns[i]), i, int(j)))
            paired_right.add(int(j))
        else:
            items.append((int(left_ns[i]), i, None))
    items += [(int(right_ns[j]), None, j) for j in range(right_ns.size) if j not in paired_right]
    items.sort(key=lambda item: (item[0], item[1] is None))
    return [(i, j) for _, i, j in items]


def image_size(first: dict[str, np.ndarray], choice: TopicChoice, *, where: Path) -> tuple[int, int]:
    """(w, h) of a camera's images from the first image of each side (``first``: by side, or "stereo").

    Raises:
        InputError: Naming the bag, without images, with odd side-by-side ones, or sides of two sizes.
    """
    if not first:
        sides = ("stereo",) if choice.stereo else ("left", "right")
        raise InputError(where, f"no image messages on {', '.join(getattr(choice, s) for s in sides)}")
    if choice.stereo:
        h, w2 = first["stereo"].shape[:2]
        if w2 % 2:
            raise InputError(where, f"{choice.stereo}: side-by-side images are {w2} pixels wide, an odd number")
        return (w2 // 2, h)
    shapes = {side: image.shape[:2] for side, image in first.items()}
    if len(set(shapes.values())) > 1:
        raise InputError(
            where,
            f"the left images are {shapes['left'][1]}x{shapes['left'][0]}, "
            f"the right {shapes['right'][1]}x{shapes['right'][0]}",
        )
    h, w = next(iter(shapes.values()))
    return (w, h)


def frames_of(refs: dict[str, list], *, stereo: bool, tolerance_ns: int) -> list[tuple[Any, Any]]:
    """The clip's frames as (left, right) message references (right None for a side-by-side image).

    Left and right are paired by stamp (:func:`pair_stamps`); an image without a partner is a
    frame of its own, its other side None.
    """
    if stereo:
        return [(r, None) for r in refs["stereo"]]
    pairs = pair_stamps(
        np.array([r.stamp_ns for r in refs["left"]], np.int64),
        np.array([r.stamp_ns for r in refs["right"]], np.int64),
        tolerance_ns,
    )
    return [(None if i is None else refs["left"][i], None if j is None else refs["right"][j]) for i, j in pairs]
