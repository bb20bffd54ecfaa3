"""Bounded, safe reading of what users and senders give: files, JSON, YAML and image headers.

Every reader here checks before it parses:
- a file must be a regular file, whatever a link points to (no FIFO, which would hang the
  reader, no device such as /dev/zero, which never ends), and no bigger than its cap;
- JSON is scanned for its nesting depth and number of elements before ``json.loads`` (a header
  nested 100,000 deep is a RecursionError inside the parser), and NaN / Infinity / 1e999 are
  refused, since nothing stored may fail to encode later;
- YAML's events are counted with every alias expanded before anything is built (the "billion
  laughs" is a few hundred bytes and a billion values);
- an image's width and height are read from its PNG or JPEG header before it is decoded.

Errors are :class:`~opal.status.InputError`: one line naming the file and the problem, never the
file's contents (a link to /etc/passwd must not print its first line).
"""

from __future__ import annotations

import io
import json
import math
import os
import re
import stat
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from opal.status import InputError

_KINDS = (
    (stat.S_ISDIR, "a folder"),
    (stat.S_ISFIFO, "a FIFO"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
)


def _kind(mode: int) -> str:
    return next((name for test, name in _KINDS if test(mode)), "not a regular file")


def _open_regular(path: Path, *, max_bytes: int, limit: str, missing: str) -> tuple[int, int]:
    """(fd, size) of a regular file no bigger than ``max_bytes``, opened without blocking."""
    try:  # O_NONBLOCK: opening a FIFO must not wait for a writer; it is refused just below
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC | os.O_NOCTTY)
    except FileNotFoundError:
        raise InputError(path, missing) from None
    except IsADirectoryError:
        raise InputError(path, "is a folder, not a file") from None
    except OSError as exc:
        raise InputError(path, f"cannot read ({exc.strerror or exc})") from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise InputError(path, f"not a regular file ({_kind(info.st_mode)})")
        if info.st_size > max_bytes:
            raise InputError(path, f"is {info.st_size} bytes, over the limit of {max_bytes} ({limit})")
    except BaseException:
        os.close(fd)
        raise
    return fd, info.st_size


def read_file(path: str | Path, *, max_bytes: int, limit: str, missing: str = "file not found") -> bytes:
    """Read a whole regular file of at most ``max_bytes``.

    Args:
        limit: The config key of ``max_bytes``, named when the file is over it.
        missing: The problem to report when the file does not exist.

    Raises:
        InputError: Naming the file: missing, not a regular file, too big, unreadable.
    """
    path = Path(path)
    fd, size = _open_regular(path, max_bytes=max_bytes, limit=limit, missing=missing)
    with os.fdopen(fd, "rb") as handle:
        data = handle.read(max_bytes + 1)  # the file may have grown since it was measured
    if len(data) > max_bytes:
        raise InputError(path, f"is over the limit of {max_bytes} bytes ({limit})")
    return data


def open_text(path: str | Path, *, max_bytes: int, limit: str, missing: str = "file not found") -> io.TextIOWrapper:
    """Open a regular text file of at most ``max_bytes`` for reading line by line (UTF-8).

    Raises:
        InputError: As :func:`read_file`.
    """
    path = Path(path)
    fd, _ = _open_regular(path, max_bytes=max_bytes, limit=limit, missing=missing)
    return io.TextIOWrapper(os.fdopen(fd, "rb"), encoding="utf-8", newline="")


def check_regular_file(path: str | Path, *, missing: str = "file not found") -> None:
    """Check that ``path`` is a regular file (for files another library opens by name).

    Raises:
        InputError: Naming the file when it is missing or not a regular file.
    """
    path = Path(path)
    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        raise InputError(path, missing) from None
    except OSError as exc:
        raise InputError(path, f"cannot read ({exc.strerror or exc})") from None
    if not stat.S_ISREG(mode):
        raise InputError(path, f"not a regular file ({_kind(mode)})")


def describe(value: Any) -> str:
    """A value for an error message without echoing text: numbers as they are, else the kind."""
    if value is None or isinstance(value, bool):
        return repr(value)
    if isinstance(value, int):
        return repr(value) if abs(value) < 10**15 else "a very large integer"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, str):
        return f"a string of {len(value)} characters"
    if isinstance(value, list | tuple):
        return f"a list of {len(value)} items"
    if isinstance(value, dict):
        return f"a mapping of {len(value)} keys"
    return f"a {type(value).__name__}"


# -- JSON ------------------------------------------------------------------------------------

_JSON_STRING = re.compile(rb'"(?:[^"\\]|\\.)*"', re.DOTALL)
_NOT_STRUCTURE = bytes(b for b in range(256) if b not in b"[]{},")
_DEPTH_STEP = np.zeros(256, dtype=np.int64)
_DEPTH_STEP[[ord("["), ord("{")]] = 1
_DEPTH_STEP[[ord("]"), ord("}")]] = -1


def json_shape(data: bytes) -> tuple[int, int]:
    """(deepest nesting, an upper bound of the elements) of JSON text, without parsing it.

    Strings are blanked first (their brackets do not count); then the brackets' running sum
    is the depth, and commas plus containers bound the number of values. Linear, in C.
    """
    structure = _JSON_STRING.sub(b'""', data).translate(None, _NOT_STRUCTURE)
    codes = np.frombuffer(structure, dtype=np.uint8)
    depth = deepest = 0
    for start in range(0, codes.size, 1 << 20):
        running = np.cumsum(_DEPTH_STEP[codes[start : start + (1 << 20)]]) + depth
        deepest, depth = max(deepest, int(running.max())), int(running[-1])
    elements = structure.count(b",") + structure.count(b"[") + structure.count(b"{") + 1
    return deepest, elements


def _finite_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise ValueError(f"number {text[:30]} is beyond a float's range")
    return value


def _no_constant(name: str) -> float:
    raise ValueError(f"{name} is not a number JSON may hold here")


def loads_json(data: bytes, *, source: str | Path, max_depth: int, max_elements: int) -> Any:
    """Parse JSON bounded in depth and size, with only finite numbers.

    Raises:
        InputError: Naming ``source``: too deep, too many elements, not UTF-8 JSON, a number
            that is NaN, infinite or beyond a float's range.
    """
    depth, elements = json_shape(data)
    if depth > max_depth:
        raise InputError(source, f"JSON nested {depth} deep, the limit is {max_depth} (limits.max_nesting)")
    if elements > max_elements:
        raise InputError(
            source, f"JSON of about {elements} values, the limit is {max_elements} (limits.max_json_elements)"
        )
    try:
        return json.loads(data.decode("utf-8"), parse_float=_finite_float, parse_constant=_no_constant)
    except UnicodeDecodeError:
        raise InputError(source, "not UTF-8 text") from None
    except json.JSONDecodeError as exc:
        raise InputError(source, f"not valid JSON (line {exc.lineno}: {exc.msg})") from None
    except (ValueError, RecursionError) as exc:  # parse_float's refusals, a huge integer
        raise InputError(source, f"not valid JSON here ({str(exc)[:80]})") from None


def read_json(
    path: str | Path, *, max_bytes: int, max_depth: int, max_elements: int, limit: str, missing: str = "file not found"
) -> Any:
    """Read a JSON file with :func:`read_file`'s and :func:`loads_json`'s bounds."""
    data = read_file(path, max_bytes=max_bytes, limit=limit, missing=missing)
    return loads_json(data, source=path, max_depth=max_depth, max_elements=max_elements)


# -- YAML ------------------------------------------------------------------------------------


def _count_yaml(text: str, *, source: str | Path, max_depth: int, max_nodes: int) -> None:
    """Walk YAML's events (no recursion, nothing built) counting nodes with aliases expanded."""
    sizes: dict[str, int] = {}  # anchor -> the nodes it stands for
    open_nodes: list[tuple[str | None, int]] = []  # (anchor, count when it began)
    count = 0
    for event in yaml.parse(text, Loader=yaml.SafeLoader):
        if isinstance(event, yaml.AliasEvent):
            if any(anchor == event.anchor for anchor, _ in open_nodes):
                raise InputError(source, "a YAML alias refers to the value it is inside (a loop)")
            count += sizes.get(event.anchor, 1)
        elif isinstance(event, yaml.ScalarEvent):
            count += 1
            if event.anchor:
                sizes[event.anchor] = 1
        elif isinstance(event, yaml.SequenceStartEvent | yaml.MappingStartEvent):
            count += 1
            open_nodes.append((event.anchor, count))
            if len(open_nodes) > max_depth:
                raise InputError(source, f"YAML nested deeper than {max_depth} (limits.max_nesting)")
        elif isinstance(event, yaml.SequenceEndEvent | yaml.MappingEndEvent):
            anchor, began = open_nodes.pop()
            if anchor:
                sizes[anchor] = count - began + 1
        if count > max_nodes:
            raise InputError(
                source, f"more than {max_nodes} YAML values once aliases are expanded (limits.max_yaml_nodes)"
            )


def loads_yaml(data: bytes | str, *, source: str | Path, max_depth: int, max_nodes: int) -> Any:
    """Parse YAML (safe types only) bounded in depth and in values, every alias counted expanded.

    Aliases (``*name`` standing for an earlier ``&name``) stay allowed, as any YAML writer may
    use them; what they expand to counts against ``max_nodes``.

    Raises:
        InputError: Naming ``source``: not UTF-8, not valid YAML (with its line), too deep, too
            many values.
    """
    try:
        text = data.decode("utf-8") if isinstance(data, bytes) else data
    except UnicodeDecodeError:
        raise InputError(source, "not UTF-8 text") from None
    try:
        _count_yaml(text, source=source, max_depth=max_depth, max_nodes=max_nodes)
        return yaml.load(text, Loader=yaml.SafeLoader)  # noqa: S506 - SafeLoader
    except InputError:
        raise
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise InputError(source, f"not valid YAML{where}") from None
    except (ValueError, OverflowError, RecursionError):  # e.g. an integer of 5,000 digits
        raise InputError(source, "not valid YAML (a value cannot be read)") from None


def read_yaml(
    path: str | Path, *, max_bytes: int, max_depth: int, max_nodes: int, missing: str = "file not found"
) -> Any:
    """Read a YAML file with :func:`read_file`'s and :func:`loads_yaml`'s bounds."""
    data = read_file(path, max_bytes=max_bytes, limit="limits.max_yaml_bytes", missing=missing)
    return loads_yaml(data, source=path, max_depth=max_depth, max_nodes=max_nodes)


# -- image headers ---------------------------------------------------------------------------

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_JPEG_SOF = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}  # start-of-frame markers (not DHT, JPG, DAC)
_JPEG_STANDALONE = frozenset(range(0xD0, 0xD8)) | {0x01}


@dataclass(frozen=True, slots=True, kw_only=True)
class ImageHeader:
    """What an encoded image says of itself before it is decoded."""

    format: str  # "png" or "jpeg"
    width_px: int
    height_px: int
    bit_depth: int  # bits per sample


def read_image_header(data: bytes) -> ImageHeader:
    """The format, size and bit depth of a PNG or JPEG from its first bytes (nothing decoded).

    Raises:
        ValueError: Not a PNG or JPEG, or a header cut short or malformed.
    """
    if data[:8] == PNG_SIGNATURE:
        if len(data) < 26 or data[12:16] != b"IHDR":
            raise ValueError("PNG without its IHDR header")
        width, height, depth = struct.unpack("!IIB", data[16:25])
        return ImageHeader(format="png", width_px=width, height_px=height, bit_depth=depth)
    if data[:2] == b"\xff\xd8":
        pos = 2
        while pos + 4 <= len(data):
            if data[pos] != 0xFF:
                raise ValueError("malformed JPEG (a segment without its marker)")
            marker = data[pos + 1]
            if marker == 0xFF:  # fill byte
                pos += 1
                continue
            if marker in _JPEG_STANDALONE:
                pos += 2
                continue
            length = struct.unpack("!H", data[pos + 2 : pos + 4])[0]
            if marker in _JPEG_SOF:
                if pos + 9 > len(data) or length < 7:
                    break
                depth, height, width = struct.unpack("!BHH", data[pos + 4 : pos + 9])
                return ImageHeader(format="jpeg", width_px=width, height_px=height, bit_depth=depth)
            if marker == 0xDA or length < 2:  # image data before any frame header
                break
            pos += 2 + length
        raise ValueError("JPEG without a frame header")
    raise ValueError("not a PNG or JPEG image")
