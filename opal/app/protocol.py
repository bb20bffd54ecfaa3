"""The wire protocol of ``opal serve``: length-prefixed messages, a JSON header and a binary payload.

A message is::

    prefix   8 bytes: the header's length and the payload's length, unsigned 32-bit big-endian
    header   UTF-8 JSON object with a "type"
    payload  bytes (a frame request: the left image's bytes, then the right's)

Requests (client -> server):
    {"type": "frame", "frame": 12, "t_s": 14.0, "encoding": "png" | "raw", "shape": [480, 640] (raw
     only; [h, w] gray or [h, w, 3] BGR), "left_bytes": N, "right_bytes": M,
     "odometry": [[t_s, left_rev, right_rev], ...], "imu": [[t_s, gx, gy, gz, ax, ay, az], ...]}
        the rows are those logged since the last request (they may run past the frame's time);
        an image of 0 bytes is a frame the camera did not deliver (reported with code 20)
    {"type": "status"}   {"type": "reset"}   {"type": "save"}
Replies (server -> client), no payload:
    {"type": "report", "report": {...}}        the frame's report, as a line of ``opal run``
    {"type": "status", ...}  {"type": "reset"}  {"type": "saved", "path": ...}
    {"type": "error", "code": 20 | 30, "message": "..."}   20: malformed, oversized, implausible or
        timed-out message; 30: an internal error. Either way the request changed nothing and the
        server closes the connection (and goes on serving the next one)
    {"type": "refused", "message": "..."}      another client is connected (one at a time)
"""

from __future__ import annotations

import json
import math
import socket
import struct
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from opal.clip import DEFAULT_LIMITS, StereoPair, check_image, decode_image
from opal.safe_io import describe, loads_json
from opal.status import FrameError, InputError, StatusCode

PREFIX = struct.Struct("!II")
REQUESTS = ("frame", "status", "reset", "save")
REPLIES = ("report", "status", "reset", "saved", "error", "refused")
ENCODINGS = ("png", "raw")
MAX_FRAME_NUMBER = 2**53 - 1  # the largest integer every JSON reader keeps exactly


class ProtocolError(Exception):
    """A message that breaks the protocol; the reply is an error with code 20, then the close."""

    code = StatusCode.BAD_FRAME


class ConnectionClosed(Exception):
    """The peer closed the connection between two messages (a clean end)."""


# -- framing --------------------------------------------------------------------------------


def encode(header: dict[str, Any], payload: bytes = b"") -> bytes:
    """One message's bytes."""
    body = json.dumps(header, separators=(",", ":"), allow_nan=False).encode("utf-8")
    return PREFIX.pack(len(body), len(payload)) + body + payload


def send_message(sock: socket.socket, header: dict[str, Any], payload: bytes = b"") -> None:
    """Send one message (all of it)."""
    sock.sendall(encode(header, payload))


def read_message(
    sock: socket.socket,
    *,
    max_header_bytes: int,
    max_message_bytes: int,
    timeout_s: float | None = None,
    max_depth: int = DEFAULT_LIMITS.max_nesting,
    types: tuple[str, ...] = REQUESTS,
) -> tuple[dict[str, Any], bytes]:
    """Read one whole message from ``sock``.

    Args:
        timeout_s: The whole message must arrive within this of its first byte (a sender
            dripping a byte a second is cut off then, not served for ever); None: the socket's
            own timeout bounds each wait instead. The wait for the first byte is the socket's.
        max_depth: The header's deepest nesting (``limits.max_nesting``; a frame request's is 3).

    Raises:
        ConnectionClosed: The peer closed before a message began.
        ProtocolError: A size over the caps, a header that is no JSON object with a known
            type (or nested too deep), a message cut short, or one not whole in time.
    """
    receiver = _Receiver(sock, timeout_s)
    try:
        prefix = receiver.exact(PREFIX.size, at_start=True)
        header_bytes, payload_bytes = PREFIX.unpack(prefix)
        if header_bytes == 0:
            raise ProtocolError("empty header")
        if header_bytes > max_header_bytes:
            raise ProtocolError(f"header of {header_bytes} bytes: the limit is {max_header_bytes}")
        if PREFIX.size + header_bytes + payload_bytes > max_message_bytes:
            raise ProtocolError(
                f"message of {PREFIX.size + header_bytes + payload_bytes} bytes: the limit is {max_message_bytes}"
            )
        header = parse_header(receiver.exact(header_bytes), types, max_depth=max_depth)
        return header, receiver.exact(payload_bytes)
    finally:
        receiver.restore()


def parse_header(
    data: bytes, types: tuple[str, ...] = REQUESTS, *, max_depth: int = DEFAULT_LIMITS.max_nesting
) -> dict[str, Any]:
    """A header's JSON object, whose "type" is one of ``types``.

    Its depth is checked before it is parsed (a header nested 100,000 deep is 200 KB), and
    NaN / Infinity are refused.

    Raises:
        ProtocolError: Not UTF-8 JSON, nested too deep, not an object, or no known "type".
    """
    try:
        header = loads_json(bytes(data), source="header", max_depth=max_depth, max_elements=len(data) + 1)
    except InputError as exc:
        raise ProtocolError(f"header: {exc.problem}") from None
    if not isinstance(header, dict):
        raise ProtocolError(f"header must be a JSON object, got {type(header).__name__}")
    kind = header.get("type")
    if kind not in types:
        shown = repr(kind) if isinstance(kind, str) and len(kind) <= 20 else "another value"
        raise ProtocolError(f"unknown message type {shown} (known: {', '.join(types)})")
    return header


class _Receiver:
    """Reads exact byte counts from a socket within one deadline for the whole message."""

    def __init__(self, sock: socket.socket, timeout_s: float | None) -> None:
        self.sock, self.timeout_s = sock, timeout_s
        self.original = sock.gettimeout()
        self.deadline: float | None = None
        self.got = 0

    def restore(self) -> None:
        try:
            self.sock.settimeout(self.original)
        except OSError:
            pass

    def exact(self, n: int, *, at_start: bool = False) -> bytes:
        chunks, got = [], 0
        while got < n:
            if self.deadline is not None:
                left = self.deadline - time.monotonic()
                if left <= 0:
                    raise ProtocolError(
                        f"timed out: the message was not whole within {self.timeout_s:g} s ({self.got} bytes came)"
                    )
                self.sock.settimeout(left)
            try:
                chunk = self.sock.recv(min(n - got, 1 << 20))
            except TimeoutError:
                raise ProtocolError(f"timed out with {got} of {n} bytes read ({self.got} of the message)") from None
            except OSError as exc:
                raise ConnectionClosed(f"connection lost ({exc})") from None
            if not chunk:
                if at_start and got == 0:
                    raise ConnectionClosed("closed by the peer")
                raise ProtocolError(f"message cut short: {got} of {n} bytes")
            if self.deadline is None and self.timeout_s is not None:
                self.deadline = time.monotonic() + self.timeout_s  # the message has begun
            chunks.append(chunk)
            got += len(chunk)
            self.got += len(chunk)
        return b"".join(chunks)


# -- frame requests -------------------------------------------------------------------------


@dataclass(frozen=True, slots=True, kw_only=True)
class FrameRequest:
    """A validated frame request. legs_rows (N, 3) and imu_rows (M, 7) float64."""

    frame: int
    t_s: float
    encoding: str
    shape: tuple[int, ...] | None
    left: bytes
    right: bytes
    legs_rows: np.ndarray
    imu_rows: np.ndarray


def parse_frame(header: dict[str, Any], payload: bytes) -> FrameRequest:
    """Check a frame request's fields against its payload.

    Raises:
        ProtocolError: Naming the field that is missing or wrong.
    """
    frame = header.get("frame")
    if not isinstance(frame, int) or isinstance(frame, bool) or not 0 <= frame <= MAX_FRAME_NUMBER:
        raise ProtocolError(f"frame: must be an integer in [0, 2^53), got {describe(frame)}")
    t_s = header.get("t_s")
    if not isinstance(t_s, (int, float)) or isinstance(t_s, bool) or not math.isfinite(t_s):
        raise ProtocolError(f"t_s: must be a finite number, got {describe(t_s)}")
    encoding = header.get("encoding")
    if encoding not in ENCODINGS:
        raise ProtocolError(f"encoding: must be one of {', '.join(ENCODINGS)}, got {describe(encoding)}")
    sizes = []
    for name in ("left_bytes", "right_bytes"):
        value = header.get(name)
        if not isinstance(value, int) or isinstance(value, bool) or value < 0:
            raise ProtocolError(f"{name}: must be an integer >= 0, got {describe(value)}")
        sizes.append(value)
    if sum(sizes) != len(payload):
        raise ProtocolError(f"left_bytes + right_bytes = {sum(sizes)}, the payload has {len(payload)}")
    shape = None
    if encoding == "raw":
        shape = header.get("shape")
        if (
            not isinstance(shape, list)
            or len(shape) not in (2, 3)
            or not all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in shape)
            or (len(shape) == 3 and shape[2] != 3)
        ):
            raise ProtocolError(f"shape: must be [h, w] or [h, w, 3] positive integers, got {describe(shape)}")
        shape = tuple(shape)
        expected = math.prod(shape)
        for name, size in zip(("left_bytes", "right_bytes"), sizes):
            if size not in (0, expected):
                raise ProtocolError(
                    f"{name}: {size} bytes for a raw image of shape {list(shape)} "
                    f"({expected} bytes, or 0 for a missing image)"
                )
    return FrameRequest(
        frame=frame,
        t_s=float(t_s),
        encoding=encoding,
        shape=shape,
        left=payload[: sizes[0]],
        right=payload[sizes[0] :],
        legs_rows=_rows(header.get("odometry", []), 3, "odometry"),
        imu_rows=_rows(header.get("imu", []), 7, "imu"),
    )


def _rows(value: Any, width: int, name: str) -> np.ndarray:
    if not isinstance(value, list) or not all(
        isinstance(row, list)
        and len(row) == width
        and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in row)
        for row in value
    ):
        raise ProtocolError(f"{name}: must be a list of rows of {width} numbers")
    try:
        rows = np.array(value, dtype=np.float64).reshape(-1, width)
    except OverflowError:  # an integer beyond a float
        raise ProtocolError(f"{name}: every value must be a finite number") from None
    if not np.all(np.isfinite(rows)):
        raise ProtocolError(f"{name}: every value must be a finite number")
    return rows


def decode_pair(request: FrameRequest, size: tuple[int, int]) -> StereoPair | FrameError:
    """The request's images, checked against the camera's ``size`` (w, h), or the frame's error."""
    images = []
    for side, data in (("left", request.left), ("right", request.right)):
        where = f"request frame {request.frame} {side} image"
        if not data:
            return FrameError(where, "image missing (0 bytes)")
        try:
            if request.encoding == "png":
                images.append(decode_image(data, where, size))
            else:
                images.append(check_image(np.frombuffer(data, dtype=np.uint8).reshape(request.shape), where, size))
        except FrameError as exc:  # without its traceback: its frames hold the decoded arrays
            return exc.with_traceback(None)
    if images[0].shape != images[1].shape:
        return FrameError(
            f"request frame {request.frame}", f"right image has shape {images[1].shape}, left {images[0].shape}"
        )
    return StereoPair(frame=request.frame, t_s=request.t_s, left=images[0], right=images[1])


def frame_message(
    frame: int,
    t_s: float,
    left: bytes,
    right: bytes,
    *,
    encoding: str = "png",
    shape: tuple[int, ...] | None = None,
    legs_rows=(),
    imu_rows=(),
) -> bytes:
    """A frame request's bytes (the client's side of :func:`parse_frame`)."""
    header = {
        "type": "frame",
        "frame": int(frame),
        "t_s": float(t_s),
        "encoding": encoding,
        "left_bytes": len(left),
        "right_bytes": len(right),
        "odometry": np.asarray(legs_rows, dtype=np.float64).reshape(-1, 3).tolist(),
        "imu": np.asarray(imu_rows, dtype=np.float64).reshape(-1, 7).tolist(),
    }
    if shape is not None:
        header["shape"] = [int(v) for v in shape]
    return encode(header, left + right)
