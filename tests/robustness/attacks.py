"""Hostile inputs shared by the adversarial suite and benchmarks/probes.py (issue 26)."""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

PNG_COLOUR_TYPES = {1: 0, 2: 4, 3: 2}  # channels -> PNG colour type: gray, gray + alpha, RGB


def png_bomb(width: int, height: int, *, colour: bool = False, channels: int | None = None, level: int = 9) -> bytes:
    """A valid 8-bit PNG of width x height black pixels, compressed row by row (never held whole).

    30000 x 30000 gray is 0.87 MB and 900 MB decoded; 8000 x 8000 is 64 MB decoded.
    ``channels`` (1, 2 or 3) overrides ``colour`` (3).
    """

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack("!I", len(data)) + kind + data + struct.pack("!I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    channels = channels or (3 if colour else 1)
    ihdr = struct.pack("!IIBBBBB", width, height, 8, PNG_COLOUR_TYPES[channels], 0, 0, 0)
    compressor = zlib.compressobj(level)
    row = b"\x00" * (1 + width * channels)
    idat = b"".join(compressor.compress(row) for _ in range(height)) + compressor.flush()
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", idat) + chunk(b"IEND", b"")


def cached_png_bomb(path: Path, width: int, height: int, *, colour: bool = False) -> bytes:
    """:func:`png_bomb`, kept in ``path`` (a big one takes seconds to compress)."""
    if not path.exists():
        path.write_bytes(png_bomb(width, height, colour=colour))
    return path.read_bytes()


def jpeg_header(width: int, height: int) -> bytes:
    """The start of a baseline JPEG claiming width x height (no image data: its header is the point)."""
    sof = struct.pack("!BHHB", 8, height, width, 1) + b"\x01\x11\x00"
    return b"\xff\xd8" + b"\xff\xc0" + struct.pack("!H", len(sof) + 2) + sof + b"\xff\xd9"


def deep_json(depth: int, *, key: str = "x", kind: str = "status") -> bytes:
    """A JSON object whose ``key`` holds lists nested ``depth`` deep."""
    return f'{{"type":"{kind}","{key}":'.encode() + b"[" * depth + b"]" * depth + b"}"


BILLION_LAUGHS = """\
a: &a ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]
b: &b [*a, *a, *a, *a, *a, *a, *a, *a, *a]
c: &c [*b, *b, *b, *b, *b, *b, *b, *b, *b]
d: &d [*c, *c, *c, *c, *c, *c, *c, *c, *c]
e: &e [*d, *d, *d, *d, *d, *d, *d, *d, *d]
f: &f [*e, *e, *e, *e, *e, *e, *e, *e, *e]
g: &g [*f, *f, *f, *f, *f, *f, *f, *f, *f]
h: &h [*g, *g, *g, *g, *g, *g, *g, *g, *g]
i: &i [*h, *h, *h, *h, *h, *h, *h, *h, *h]
"""


def billion_laughs_value() -> str:
    """The laughs as one flow value (anchors inline), to put where any key's value goes."""
    levels = ['&a ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    levels += [f"&{b} [{', '.join([f'*{a}'] * 9)}]" for a, b in zip("abcdefgh", "bcdefghi")]
    return f"[{', '.join(levels)}]"


# Run as ``python KILL_AT_FIRST_WRITE FOLDER opal-args...``: SIGKILLs the process at its first
# write into FOLDER (a file object's write, which a profile hook sees as a C call), as a power
# cut or the OOM killer would, at the worst moment of a rewrite.
KILL_AT_FIRST_WRITE = r"""
import os, signal, sys
folder = os.path.realpath(sys.argv[1])
def target(file):
    name = getattr(file, "name", None)
    if isinstance(name, int):
        try:
            name = os.readlink(f"/proc/self/fd/{name}")
        except OSError:
            return None
    return os.path.realpath(name) if isinstance(name, str) else None
def hook(frame, event, arg):
    if event == "c_call" and getattr(arg, "__name__", "") == "write":
        owner = getattr(arg, "__self__", None)
        path = target(owner) if owner is not None else None
        if path and os.path.dirname(path) == folder:
            os.kill(os.getpid(), signal.SIGKILL)
sys.setprofile(hook)
from opal.app.cli import main
sys.exit(main(sys.argv[2:]))
"""
