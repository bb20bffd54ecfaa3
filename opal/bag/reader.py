"""Read a ROS bag as a clip: stereo pairs, calibration, IMU and leg logs.

Topics are chosen by :mod:`opal.bag.topics` (message type, ``left``/``right`` in the names, or
the ``bag`` section); every image's stamp is read once and left and right paired by stamp (an
image without a partner is a frame that reads as code 20). Images are decoded when read.

Conventions taken from ROS: header stamps are the time of the data (the bag's receive time where
a stamp is zero); the IMU message is in the rover frame (REP 103: x forward, y left, z up, the
acceleration with gravity); a tripod's ``JointState`` position is its shaft angle in radians,
cumulative (an angle wrapped to +-pi is unwrapped), so revolutions = angle / 2 pi. The
calibration comes from the two ``CameraInfo`` topics (K, D, R, P: see
:func:`opal.bag.messages.calibration_from_camera_info`), the mount from the config, unless a calibration.yaml is
given.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from opal.bag import require_rosbags
from opal.bag.config import BagConfig
from opal.bag.messages import (
    calibration_from_camera_info,
    image_from_message,
    stamp_ns,
)
from opal.bag.topics import TopicSummary, choose_topics, frames_of, image_size
from opal.calibration import Mount, StereoCalibration, calibration_to_dict
from opal.clip import (
    ClipInfo,
    FrameTimes,
    StereoLayout,
    StereoPair,
    Truth,
)
from opal.config import CameraConfig
from opal.status import FrameError, InputError
from vocab.logs import ImuLog, OdometryLog

log = logging.getLogger(__name__)

CLIP_NAME_KEY = "opal_clip"  # a rosbag2's metadata custom_data: the clip opal export wrote it from


@dataclass(frozen=True, slots=True, kw_only=True)
class BagOptions:
    """How to read a bag.

    How to read a bag: the config's ``bag`` section, the camera mount, and a calibration
    that replaces the bag's CameraInfo (``--calibration``; its own mount then counts).
    """

    config: BagConfig = field(default_factory=BagConfig)
    mount: Mount = field(default_factory=lambda: Mount(height_m=CameraConfig().height_m))  # the config's default
    calibration: StereoCalibration | None = None


@dataclass(frozen=True, slots=True)
class _Ref:
    """Where an image message is in the bag.

    Where an image message is: its bag timestamp, its rank among the topic's messages at that
    timestamp, and its header stamp.
    """

    log_ns: int
    rank: int
    stamp_ns: int


class BagClip:
    """An opened bag with the interface of :class:`opal.clip.Clip`. Use :func:`open_bag`."""

    def __init__(self, path: Path, options: BagOptions) -> None:
        require_rosbags(path)
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore

        self.path = path
        self.options = options
        self.notes: list[str] = []  # what a user should know about the reading (inspect prints it)
        try:
            self._reader = AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
            self._reader.open()
        except Exception as exc:  # rosbags raises many kinds on a broken bag; one line for any
            raise InputError(path, f"cannot be read as a ROS bag ({type(exc).__name__}: {exc})") from None
        try:
            self._open()
        except BaseException:
            self.close()
            raise

    # -- opening -----------------------------------------------------------------------------

    def _open(self) -> None:
        reader, config = self._reader, self.options.config
        self._connections: dict[str, list[Any]] = {}
        for connection in reader.connections:
            self._connections.setdefault(connection.topic, []).append(connection)
        types = {topic: conns[0].msgtype for topic, conns in self._connections.items()}
        self.choice = choose_topics(types, config, where=self.path)
        roles = self.choice.roles()
        sides = ("stereo",) if self.choice.stereo else ("left", "right")
        refs = {side: self._scan(getattr(self.choice, side)) for side in sides}
        scanned = {getattr(self.choice, side): [r.log_ns for r in refs[side]] for side in sides}
        self.topics = tuple(
            TopicSummary(
                name=topic,
                msgtype=types[topic],
                count=sum(c.msgcount for c in conns),
                rate_hz=self._rate(topic, scanned.get(topic)) if topic in roles else None,
                role=roles.get(topic, ""),
            )
            for topic, conns in sorted(self._connections.items())
        )
        first = {
            side: self._read_image(getattr(self.choice, side), refs[side][0], None) for side in sides if refs[side]
        }
        size = image_size(first, self.choice, where=self.path)
        self._size = size
        main = refs["stereo" if self.choice.stereo else "left"] or refs.get("right", [])
        stamps = np.array([r.stamp_ns for r in main], np.int64)
        interval_ns = int(np.median(np.diff(stamps))) if stamps.size >= 2 else 1_000_000_000
        if interval_ns <= 0:
            raise InputError(self.path, "the image stamps do not advance (median interval 0)")
        self.interval_s = interval_ns / 1e9
        self.tolerance_s = config.pair_tolerance * self.interval_s
        self._frames = frames_of(refs, stereo=bool(self.choice.stereo), tolerance_ns=int(round(self.tolerance_s * 1e9)))
        self.unpaired = {
            "left": sum(1 for a, b in self._frames if b is None and a is not None and not self.choice.stereo),
            "right": sum(1 for a, _ in self._frames if a is None),
        }
        t_ns = np.array([(a or b).stamp_ns for a, b in self._frames], np.int64)
        self.times = FrameTimes(frame=np.arange(t_ns.size, dtype=np.int64), t_s=t_ns / 1e9)
        self.calibration = self.options.calibration or self._calibration()
        if self.calibration.image_size != size:
            raise InputError(
                self.path,
                f"the images are {size[0]}x{size[1]}, the calibration "
                f"{self.calibration.image_size[0]}x{self.calibration.image_size[1]}",
            )
        self.info = ClipInfo(
            name=self._name(),
            fps=1.0 / self.interval_s,
            image_size=size,
            stereo=StereoLayout.SIDE_BY_SIDE if self.choice.stereo else StereoLayout.PAIRS,
        )

    def _messages(self, topic: str, start: int | None = None, stop: int | None = None) -> Iterator[tuple[int, Any]]:
        for connection, log_ns, raw in self._reader.messages(
            connections=self._connections[topic], start=start, stop=stop
        ):
            try:
                message = self._reader.deserialize(raw, connection.msgtype)
            except Exception as exc:  # a torn message: rosbags raises its own kinds
                raise FrameError(
                    f"{self.path} {topic}",
                    f"message at {log_ns / 1e9:.3f} s does not deserialize ({type(exc).__name__})",
                ) from None
            yield log_ns, message

    def _scan(self, topic: str) -> list[_Ref]:
        """Every image message's place and header stamp, in stamp order (one pass, no decoding)."""
        refs, previous_log, rank, torn = [], None, 0, 0
        iterator = self._reader.messages(connections=self._connections[topic])
        for connection, log_ns, raw in iterator:
            rank = rank + 1 if log_ns == previous_log else 0
            previous_log = log_ns
            try:
                stamp = stamp_ns(self._reader.deserialize(raw, connection.msgtype))
            except Exception:  # counted and said below: the frame is missing from the bag
                torn += 1
                continue
            refs.append(_Ref(log_ns=log_ns, rank=rank, stamp_ns=stamp))
        if len(refs) > 1 and not any(r.stamp_ns for r in refs):  # a driver that does not stamp
            refs = [_Ref(log_ns=r.log_ns, rank=r.rank, stamp_ns=r.log_ns) for r in refs]
            self.notes.append(f"{topic}: the images have no header stamps: timed by the bag's receive times")
        refs.sort(key=lambda r: r.stamp_ns)
        unique = [r for k, r in enumerate(refs) if k == 0 or r.stamp_ns != refs[k - 1].stamp_ns]
        if torn:
            self.notes.append(f"{topic}: {torn} messages do not deserialize: left out")
        if len(unique) < len(refs):
            self.notes.append(f"{topic}: {len(refs) - len(unique)} images repeat an earlier stamp: left out")
        for note in self.notes:
            log.warning("%s: %s", self.path, note)
        return unique

    def _name(self) -> str:
        """The clip's name that ``opal export`` kept in a rosbag2's metadata, else the bag's own."""
        if self.path.is_dir():
            import yaml

            try:
                info = yaml.safe_load((self.path / "metadata.yaml").read_text(encoding="utf-8"))
                name = (info["rosbag2_bagfile_information"].get("custom_data") or {}).get(CLIP_NAME_KEY)
                if isinstance(name, str) and name:
                    return name
            except (OSError, ValueError, KeyError, TypeError, AttributeError, yaml.YAMLError):
                pass  # rosbags read it already: a metadata.yaml it takes is fine without the name
        return self.path.stem if self.path.is_file() else self.path.name

    def _rate(self, topic: str, times: list[int] | None) -> float | None:
        """Messages a second over the topic's own span.

        Messages a second over the topic's own span (the bag's timestamps; no decoding; the
        image topics' from their scan, so their data is read once).
        """
        if times is None:
            times = [log_ns for _, log_ns, _ in self._reader.messages(connections=self._connections[topic])]
        times = sorted(times)
        span_ns = times[-1] - times[0] if len(times) >= 2 else 0
        return (len(times) - 1) * 1e9 / span_ns if span_ns > 0 else None

    def _read_image(self, topic: str, ref: _Ref, size: tuple[int, int] | None) -> np.ndarray:
        where = f"{self.path} {topic} at {ref.stamp_ns / 1e9:.3f} s"
        msgtype = self._connections[topic][0].msgtype
        for rank, (_, message) in enumerate(self._messages(topic, ref.log_ns, ref.log_ns + 1)):
            if rank == ref.rank:
                return image_from_message(message, msgtype, where, size)
        raise FrameError(where, "image message not found again in the bag")

    def _first(self, topic: str) -> Any:
        for _, message in self._messages(topic):
            return message
        raise InputError(self.path, f"{topic}: no messages")

    def _calibration(self) -> StereoCalibration:
        if not (self.choice.left_info and self.choice.right_info):
            raise InputError(
                self.path,
                "no CameraInfo topics for the left and right cameras: give --calibration "
                "calibration.yaml (or name them: --left-topic beside its camera_info)",
            )
        return calibration_from_camera_info(
            self._first(self.choice.left_info),
            self._first(self.choice.right_info),
            self.options.mount,
            where=f"{self.path} {self.choice.left_info} + {self.choice.right_info}",
        )

    # -- the Clip interface ------------------------------------------------------------------

    def __len__(self) -> int:
        return len(self._frames)

    def __enter__(self) -> BagClip:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Close the bag's files."""
        reader, self._reader = getattr(self, "_reader", None), None
        if reader is not None and reader.stack is not None:
            reader.close()

    def has(self, name: str) -> bool:
        """Whether the bag has what the clip file ``name`` would hold.

        Whether the bag has what the clip file ``name`` would hold (odometry.csv: the legs'
        JointState topic, imu.csv: an Imu topic; never truth.json).
        """
        return {"odometry.csv": self.choice.legs, "imu.csv": self.choice.imu}.get(name) is not None

    def source_of(self, name: str) -> str:
        """Where the bag keeps what the clip file ``name`` would hold, for messages."""
        topic = {"odometry.csv": self.choice.legs, "imu.csv": self.choice.imu}.get(name)
        kind = {"odometry.csv": "JointState (legs)", "imu.csv": "Imu"}.get(name, name)
        return f"{self.path} {topic}" if topic else f"{self.path}'s {kind} topic"

    def read_imu(self) -> ImuLog:
        """The IMU topic as a log (header stamps; rad/s and m/s2 in the rover frame).

        Raises:
            InputError: When the topic has fewer than two messages or values that are not finite.
        """
        topic = self.choice.imu
        rows = [
            (
                stamp_ns(m),
                log_ns,
                m.angular_velocity.x,
                m.angular_velocity.y,
                m.angular_velocity.z,
                m.linear_acceleration.x,
                m.linear_acceleration.y,
                m.linear_acceleration.z,
            )
            for log_ns, m in self._log_messages(topic)
        ]
        table = self._log_table(topic, rows)
        return ImuLog(t_s=table[:, 0], gyro_rad_s=table[:, 1:4], accel_m_s2=table[:, 4:7])

    def read_odometry(self) -> OdometryLog:
        """The legs' JointState topic as cumulative revolutions of each tripod.

        Raises:
            InputError: When no message names both joints (``bag.left_joint``/``right_joint``).
        """
        topic, config = self.choice.legs, self.options.config
        rows, seen = [], set()
        for log_ns, m in self._log_messages(topic):
            names = list(m.name)
            seen.update(names)
            if config.left_joint in names and config.right_joint in names:
                position = np.asarray(m.position, np.float64)
                rows.append(
                    (
                        stamp_ns(m),
                        log_ns,
                        position[names.index(config.left_joint)],
                        position[names.index(config.right_joint)],
                    )
                )
        if not rows:
            raise InputError(
                self.source_of("odometry.csv"),
                f"no JointState names both {config.left_joint!r} and {config.right_joint!r} "
                f"(names seen: {', '.join(sorted(seen)) or 'none'}); set bag.left_joint and bag.right_joint",
            )
        table = self._log_table(topic, rows)
        angles = table[:, 1:3]
        if np.all(np.abs(angles) <= math.pi + 1e-9) and np.any(np.abs(np.diff(angles, axis=0)) > math.pi):
            angles = np.unwrap(angles, axis=0)  # published wrapped to +-pi: made cumulative
            self.notes.append(f"{topic}: the shaft angles are wrapped to +-pi: unwrapped")
        return OdometryLog(
            t_s=table[:, 0], left_rev=angles[:, 0] / (2 * math.pi), right_rev=angles[:, 1] / (2 * math.pi)
        )

    def _log_messages(self, topic: str | None) -> Iterator[tuple[int, Any]]:
        if topic is None:
            raise InputError(self.path, "the bag has no such log topic")
        try:
            yield from self._messages(topic)
        except FrameError as exc:
            raise InputError(exc.path, exc.problem) from None

    def _log_table(self, topic: str, rows: list[tuple]) -> np.ndarray:
        """Log rows as (t_s, values...), sorted by stamp and checked.

        (stamp ns, bag time ns, values...) rows as (t_s, values...), sorted by stamp (the bag's
        time when no message is stamped), repeated stamps left out, checked finite.
        """
        stamps = np.array([r[0] for r in rows], np.int64)
        if stamps.size > 1 and not stamps.any():
            stamps = np.array([r[1] for r in rows], np.int64)
            self.notes.append(f"{topic}: the messages have no header stamps: timed by the bag's receive times")
        table = np.array([(0.0, *r[2:]) for r in rows], np.float64).reshape(len(rows), -1)
        order = np.argsort(stamps, kind="stable")
        table, stamps = table[order], stamps[order]
        keep = np.concatenate([[True], np.diff(stamps) > 0]) if stamps.size else np.zeros(0, bool)
        if not keep.all():
            self.notes.append(f"{topic}: {int((~keep).sum())} messages repeat an earlier stamp: left out")
        table, stamps = table[keep], stamps[keep]
        table[:, 0] = stamps / 1e9
        if table.shape[0] < 2:
            raise InputError(f"{self.path} {topic}", f"{table.shape[0]} usable messages; at least 2 are needed")
        if not np.all(np.isfinite(table)):
            bad = int(np.argmax(~np.all(np.isfinite(table), axis=1)))
            raise InputError(
                f"{self.path} {topic}", f"the message at {table[bad, 0]:.3f} s has a value that is not finite"
            )
        return table

    def read_truth(self) -> Truth:
        """A bag carries no truth.

        Raises:
            InputError: Always.
        """
        raise InputError(self.path, "a ROS bag carries no truth.json")

    def identity(self) -> str:
        """A digest of what the bag gives OPAL: topics, frame stamps, pairing and calibration."""
        digest = hashlib.sha256()
        digest.update(
            json.dumps(
                [
                    sorted(self.choice.roles().items()),
                    [(t.name, t.count) for t in self.topics],
                    calibration_to_dict(self.calibration),
                ],
                sort_keys=True,
            ).encode()
        )
        for left, right in self._frames:
            digest.update(f"{left and left.stamp_ns},{right and right.stamp_ns};".encode())
        return digest.hexdigest()[:16]

    def read_pair(self, index: int) -> StereoPair:
        """Read the ``index``-th frame (in stamp order).

        Raises:
            FrameError: Code 20: an image without its partner, or one that does not decode.
            IndexError: When ``index`` is outside the bag's frames.
        """
        if not 0 <= index < len(self):
            raise IndexError(f"frame index {index} outside the bag's {len(self)} frames")
        left, right = self._frames[index]
        t_s = float(self.times.t_s[index])
        if self.choice.stereo:
            both = self._read_image(self.choice.stereo, left, (2 * self._size[0], self._size[1]))
            w = self._size[0]
            return StereoPair(frame=index, t_s=t_s, left=both[:, :w], right=both[:, w:])
        tolerance = (
            f"within {1000 * self.tolerance_s:.1f} ms (bag.pair_tolerance {self.options.config.pair_tolerance:g} "
            f"of the {1000 * self.interval_s:.1f} ms frame interval)"
        )
        if right is None:
            raise FrameError(
                f"{self.path} {self.choice.left}", f"the left image at {t_s:.3f} s has no right image {tolerance}"
            )
        if left is None:
            raise FrameError(
                f"{self.path} {self.choice.right}", f"the right image at {t_s:.3f} s has no left image {tolerance}"
            )
        return StereoPair(
            frame=index,
            t_s=t_s,
            left=self._read_image(self.choice.left, left, self._size),
            right=self._read_image(self.choice.right, right, self._size),
        )

    def iter_pairs(self) -> Iterator[tuple[int, float, StereoPair | FrameError]]:
        """Yield (frame, t_s, pair or the FrameError of that frame) for every frame, in order."""
        for index in range(len(self)):
            try:
                yield index, float(self.times.t_s[index]), self.read_pair(index)
            except FrameError as exc:
                yield index, float(self.times.t_s[index]), exc


def open_bag(path: str | Path, options: BagOptions | None = None) -> BagClip:
    """Open a ROS bag as a clip (see the module's conventions).

    Raises:
        InputError: One line naming the bag (and topic) and the problem.
    """
    return BagClip(Path(path), options or BagOptions())
