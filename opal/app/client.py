"""A small client of ``opal serve`` (protocol: :mod:`opal.app.protocol`), and a clip streamer.

Example:
    with Client("127.0.0.1", 7460) as client:
        for reply in stream_clip(client, "clips/two_rocks_in_line"):
            print(reply["report"]["zone"])
"""

from __future__ import annotations

import socket
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from opal.app.protocol import REPLIES, encode, frame_message, read_message
from opal.clip import StereoLayout, open_clip
from opal.status import FrameError

MAX_REPLY_BYTES = 64 * 1024 * 1024


class ServiceError(RuntimeError):
    """The server answered with an error or refused the connection."""

    def __init__(self, reply: dict[str, Any]) -> None:
        self.reply = reply
        super().__init__(f"opal serve: {reply.get('type')} {reply.get('code', '')}: {reply.get('message')}")


class Client:
    """One connection to ``opal serve``; every call sends a request and returns the reply."""

    def __init__(self, host: str = "127.0.0.1", port: int = 7460, *, timeout_s: float = 300.0) -> None:
        self.sock = socket.create_connection((host, port), timeout=timeout_s)

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Close the connection."""
        self.sock.close()

    def send_raw(self, message: bytes) -> dict[str, Any]:
        """Send prepared message bytes; return the reply's header."""
        self.sock.sendall(message)
        header, _ = read_message(
            self.sock, max_header_bytes=MAX_REPLY_BYTES, max_message_bytes=MAX_REPLY_BYTES, types=REPLIES
        )
        return header

    def frame(
        self,
        frame: int,
        t_s: float,
        left: bytes,
        right: bytes,
        *,
        encoding: str = "png",
        shape: tuple[int, ...] | None = None,
        legs_rows=(),
        imu_rows=(),
    ) -> dict[str, Any]:
        """Send a frame (and the odometry/IMU rows since the last one); return the reply."""
        return self.send_raw(
            frame_message(
                frame, t_s, left, right, encoding=encoding, shape=shape, legs_rows=legs_rows, imu_rows=imu_rows
            )
        )

    def status(self) -> dict[str, Any]:
        """The server's status reply."""
        return self.send_raw(encode({"type": "status"}))

    def reset(self) -> dict[str, Any]:
        """Forget everything (a new world at the next frame)."""
        return self.send_raw(encode({"type": "reset"}))

    def save(self) -> dict[str, Any]:
        """Checkpoint the server's memory now."""
        return self.send_raw(encode({"type": "save"}))


def stream_clip(client: Client, clip_path: str | Path, *, start: int = 0) -> Iterator[dict[str, Any]]:
    """Send a recorded clip's frames and logs as the rover would; yield each reply.

    ``start``: the first frame index to send (after a server restart: the rows go on from the
    previous frame's time). The requests are :func:`clip_requests`'.
    """
    for _, message in clip_requests(clip_path, start=start):
        yield client.send_raw(message)


def clip_requests(clip_path: str | Path, *, start: int = 0) -> Iterator[tuple[int, bytes]]:
    """A recorded clip's frame requests as the rover's master program would send them: (frame, bytes).

    PNG pairs go as their files' bytes (a missing file as 0 bytes); a side-by-side video's
    frames go raw. Each request carries the log rows since the last one, up to its frame's time.
    """
    with open_clip(clip_path) as clip:
        legs = clip.read_odometry() if clip.has("odometry.csv") else None
        imu = clip.read_imu() if clip.has("imu.csv") else None
        legs_rows = np.empty((0, 3)) if legs is None else np.column_stack([legs.t_s, legs.left_rev, legs.right_rev])
        imu_rows = np.empty((0, 7)) if imu is None else np.column_stack([imu.t_s, imu.gyro_rad_s, imu.accel_m_s2])
        sent_legs = sent_imu = 0
        if start > 0:
            before = float(clip.times.t_s[start - 1])
            sent_legs = int(np.searchsorted(legs_rows[:, 0], before, side="right"))
            sent_imu = int(np.searchsorted(imu_rows[:, 0], before, side="right"))
        for index in range(start, len(clip)):
            frame, t_s = int(clip.times.frame[index]), float(clip.times.t_s[index])
            upto_legs = int(np.searchsorted(legs_rows[:, 0], t_s, side="right"))
            upto_imu = int(np.searchsorted(imu_rows[:, 0], t_s, side="right"))
            rows = {"legs_rows": legs_rows[sent_legs:upto_legs], "imu_rows": imu_rows[sent_imu:upto_imu]}
            sent_legs, sent_imu = upto_legs, upto_imu
            if clip.info.stereo is StereoLayout.PAIRS:
                left, right = (_file_bytes(clip.path / side / f"{frame:06d}.png") for side in ("left", "right"))
                yield frame, frame_message(frame, t_s, left, right, **rows)
                continue
            try:
                pair = clip.read_pair(index)
                left, right, shape = pair.left.tobytes(), pair.right.tobytes(), pair.left.shape
            except FrameError:
                left, right, shape = b"", b"", (clip.info.image_size[1], clip.info.image_size[0])
            yield frame, frame_message(frame, t_s, left, right, encoding="raw", shape=shape, **rows)


def _file_bytes(path: Path) -> bytes:
    return path.read_bytes() if path.is_file() else b""
