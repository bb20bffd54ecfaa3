"""``opal serve`` under attack, over real sockets, in its own process (issue 26).

A walk is streamed frame by frame; between its frames come hostile messages of every class
(sizes, depth, numbers no sensor gives, time and frame order, a message dripped byte by byte,
decompression bombs inside frames, a checkpoint that cannot be written, a SIGKILL). After all of
it the process is alive, its peak RSS stayed within 50 MB of where it started, every reply to a
valid frame equals ``opal run``'s report for that frame, and nothing but its state file was
written.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from opal.app.client import clip_requests
from opal.app.config import load_config
from opal.app.protocol import REPLIES, encode, read_message
from opal.app.runtime import run_clip
from opal.app.selftest import compare_reports
from tests.helpers import write_clip
from tests.robustness.attacks import deep_json, jpeg_header, png_bomb

CONFIG = load_config()
MESSAGE_TIMEOUT_S = 0.5  # serve.read_timeout_s for these tests (5 s by default)
BOMB_FRAME, JPEG_FRAME, UNWRITABLE_FRAME, KILLED_AFTER = 5, 8, 6, 7
RSS_MARGIN_MB = 50.0
WALK_SIZE = (160, 120)  # the smallest the detector matches at (96 disparities): frames get code 10, not 30


def _mb(pid: int, key: str) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(key + ":"):
            return int(line.split()[1]) / 1024.0
    raise KeyError(key)


class ServeProcess:
    """``opal serve`` in a child process, in a folder of its own."""

    def __init__(self, workdir: Path, calibration: Path, logs: Path, *, fresh: bool) -> None:
        self.workdir = workdir
        args = [
            sys.executable,
            "-m",
            "opal.app.cli",
            "serve",
            "--calibration",
            str(calibration),
            "--port",
            "0",
            "--state",
            "serve.state.json",
            "--set",
            f"serve.read_timeout_s={MESSAGE_TIMEOUT_S}",
        ]
        self.stderr = open(logs / f"serve-{time.monotonic_ns()}.err", "w")  # noqa: SIM115
        self.process = subprocess.Popen(
            args + (["--fresh"] if fresh else []), cwd=workdir, stdout=subprocess.PIPE, stderr=self.stderr, text=True
        )
        line = self.process.stdout.readline()
        assert "listening on" in line, line
        self.port = int(line.split("listening on ")[1].split(";")[0].split(",")[0].rsplit(":", 1)[1])

    def ask(self, message: bytes, *, shut: bool = False) -> dict:
        """Send one message on a new connection; the reply, and whether the server then closed it."""
        with socket.create_connection(("127.0.0.1", self.port), timeout=30) as sock:
            try:
                sock.sendall(message)
                if shut:
                    sock.shutdown(socket.SHUT_WR)
            except OSError:
                pass  # the server refused the message before it was all sent, and closed
            try:
                reply, _ = read_message(sock, max_header_bytes=1 << 24, max_message_bytes=1 << 24, types=REPLIES)
            except Exception as exc:  # noqa: BLE001 - a closed socket is an answer here
                return {"type": "closed", "message": str(exc), "closed": True}
            if reply["type"] == "error":  # the server closes after an error: the next read sees the end
                sock.settimeout(5)
                try:
                    reply["closed"] = sock.recv(1) == b""
                except ConnectionResetError:
                    reply["closed"] = True
                except TimeoutError:
                    reply["closed"] = False
            return reply

    def alive(self) -> bool:
        return self.process.poll() is None

    def stop(self) -> int:
        self.process.send_signal(signal.SIGTERM)
        code = self.process.wait(timeout=60)
        self.stderr.close()
        return code


@pytest.fixture(scope="module")
def walk(tmp_path_factory) -> dict:
    """A 12-frame walk with a PNG bomb (8000 x 8000, 64 MB decoded) and a JPEG claiming
    30000 x 30000 as two of its frames' left images, and ``opal run``'s reports of it."""
    root = tmp_path_factory.mktemp("hostile-serve")
    clip = write_clip(root / "clip", n_frames=12, size=WALK_SIZE)
    (clip / "left" / f"{BOMB_FRAME:06d}.png").write_bytes(png_bomb(8000, 8000, level=1))
    (clip / "left" / f"{JPEG_FRAME:06d}.png").write_bytes(jpeg_header(30000, 30000))
    run_clip(clip, CONFIG, root / "run.jsonl")
    expected = [json.loads(line) for line in (root / "run.jsonl").read_text().splitlines()]
    return {"root": root, "clip": clip, "expected": expected, "requests": dict(clip_requests(clip))}


def _split(message: bytes) -> tuple[dict, bytes]:
    header_bytes, _ = struct.unpack("!II", message[:8])
    return json.loads(message[8 : 8 + header_bytes]), message[8 + header_bytes :]


def _with(message: bytes, **changes) -> bytes:
    header, payload = _split(message)
    return encode({**header, **changes}, payload)


def _raw_header(text: str) -> bytes:
    body = text.encode()
    return struct.pack("!II", len(body), 0) + body


def hostile_messages(next_frame: bytes) -> dict[str, bytes]:
    """Messages of every class the server must refuse, built around the next valid frame."""
    header, payload = _split(next_frame)
    frame, t_s = header["frame"], header["t_s"]
    legs, imu = header["odometry"], header["imu"]
    late = [[t_s + 1000.0, 0.0, 0.0]]
    return {
        "header nested 100,000 deep": struct.pack("!II", len(deep_json(100_000, kind="frame")), 0)
        + deep_json(100_000, kind="frame"),
        "NaN in the header": _raw_header('{"type": "frame", "frame": 99, "t_s": NaN}'),
        "1e999 in the header": _raw_header('{"type": "frame", "frame": 99, "t_s": 1e999}'),
        "an integer of 5,000 digits": _raw_header('{"type": "frame", "frame": ' + "9" * 5000 + "}"),
        "a prefix claiming 2 GB": struct.pack("!II", 16, 2_000_000_000),
        "a header that is no JSON": _raw_header("{not json"),
        "an unknown type": encode({"type": "teleport"}),
        "t_s 1e150": _with(next_frame, t_s=1e150),
        "t_s a day after the last frame": _with(next_frame, t_s=t_s + 86_400.0, odometry=[], imu=[]),
        "a frame number 10^12 ahead": _with(next_frame, frame=frame + 10**12),
        "a frame number going back": _with(next_frame, frame=max(frame - 2, 0)),
        "an odometry row stamped 1e300": _with(next_frame, odometry=legs + [[1e300, 0.0, 0.0]]),
        "revolutions 1e300": _with(next_frame, odometry=[[r[0], 1e300, 1e300] for r in legs] or [[t_s, 1e300, 0.0]]),
        "legs turning 100 rev in a row": _with(next_frame, odometry=[[r[0], r[1] + 100.0, r[2]] for r in legs]),
        "a gyro at 10,000 rad/s": _with(next_frame, imu=[[r[0], 1e4, *r[2:]] for r in imu]),
        "an accelerometer at 1e6 m/s2": _with(next_frame, imu=[[*r[:4], 1e6, *r[5:]] for r in imu]),
        "rows 1000 s after their frame": _with(next_frame, odometry=legs + late),
        "rows going back in time": _with(next_frame, odometry=list(reversed(legs)))
        if len(legs) > 1
        else _with(next_frame, odometry=[[-1.0, 0.0, 0.0]]),
        "a raw image of 10^10 pixels": _with(next_frame, encoding="raw", shape=[100000, 100000]),
        "sizes that do not add up": _with(next_frame, left_bytes=len(payload) + 5),
    }


def _assert_memory_unchanged(server: ServeProcess, frames: int, last_frame: int) -> None:
    status = server.ask(encode({"type": "status"}))
    assert (status["frames"], status["last_frame"]) == (frames, last_frame), status


def _drip(server: ServeProcess, message: bytes) -> tuple[dict, float]:
    """Send a message one byte every 0.2 s; the reply and how long after the first byte it came."""
    with socket.create_connection(("127.0.0.1", server.port), timeout=10) as sock:
        sock.settimeout(0.2)
        start = time.monotonic()
        for byte in message:
            try:
                sock.sendall(bytes([byte]))
            except OSError:
                break
            try:
                data = sock.recv(1 << 16)
            except TimeoutError:
                continue
            header_bytes, _ = struct.unpack("!II", data[:8])
            return json.loads(data[8 : 8 + header_bytes]), time.monotonic() - start
    return {"type": "none"}, time.monotonic() - start


def test_serve_survives_every_hostile_message_and_answers_as_opal_run(walk, tmp_path: Path):
    workdir, logs = tmp_path / "serve", tmp_path / "logs"
    workdir.mkdir()
    logs.mkdir()
    calibration = walk["clip"] / "calibration.yaml"
    requests, expected = walk["requests"], walk["expected"]
    server = ServeProcess(workdir, calibration, logs, fresh=True)
    served = [server.ask(requests[0])["report"]]
    start_mb = _mb(server.process.pid, "VmRSS")
    for frame in (1, 2, 3):
        served.append(server.ask(requests[frame])["report"])

    for name, message in hostile_messages(requests[4]).items():
        reply = server.ask(message)
        assert reply["type"] == "error" and reply["code"] == 20 and reply["closed"], (name, reply)
        _assert_memory_unchanged(server, 4, 3)
    reply, after_s = _drip(server, encode({"type": "status"}))  # a byte every 0.2 s: never whole in time
    assert reply["type"] == "error" and "timed out" in reply["message"], reply
    assert after_s < MESSAGE_TIMEOUT_S + 0.5  # the whole message's deadline, not each byte's
    assert server.ask(encode({"type": "status"}))["type"] == "status"  # the next client at once

    for frame in (4, BOMB_FRAME):
        served.append(server.ask(requests[frame])["report"])
    state = workdir / "serve.state.json"
    state.unlink()
    state.mkdir()  # the checkpoint cannot be written: an internal failure, the frame undone
    reply = server.ask(requests[UNWRITABLE_FRAME])
    assert reply["type"] == "error" and reply["code"] == 30 and reply["closed"], reply
    state.rmdir()
    _assert_memory_unchanged(server, BOMB_FRAME + 1, BOMB_FRAME)
    for frame in (UNWRITABLE_FRAME, KILLED_AFTER):
        served.append(server.ask(requests[frame])["report"])
    assert server.alive()
    assert _mb(server.process.pid, "VmHWM") - start_mb < RSS_MARGIN_MB  # the 64 MB bomb was never decoded

    os.kill(server.process.pid, signal.SIGKILL)  # between two frames: the memory is the last answered one's
    server.process.wait()
    server = ServeProcess(workdir, calibration, logs, fresh=False)
    _assert_memory_unchanged(server, KILLED_AFTER + 1, KILLED_AFTER)
    for frame in range(KILLED_AFTER + 1, len(expected)):
        served.append(server.ask(requests[frame])["report"])
    assert server.alive()
    assert server.stop() == 0
    assert compare_reports(served, expected) == []
    assert served[BOMB_FRAME]["code"] == 20 and "not decoded" in served[BOMB_FRAME]["message"]
    assert served[JPEG_FRAME]["code"] == 20 and "30000x30000" in served[JPEG_FRAME]["message"]
    assert sorted(p.name for p in workdir.iterdir()) == ["serve.state.json"]  # nothing else written


FUZZ = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
BAD_NUMBERS = st.sampled_from([1e300, -1e300, 1e12, 4.3e9 * 2, 1e6, -1e6])


@st.composite
def refused_messages(draw, next_frame: bytes) -> bytes:
    """A message sure to be refused: junk bytes, a frame without its number, or one bad row value."""
    kind = draw(st.sampled_from(["bytes", "no frame number", "bad row"]))
    if kind == "bytes":
        return draw(st.binary(min_size=1, max_size=200))
    header, payload = _split(next_frame)
    if kind == "no frame number":
        junk = draw(st.dictionaries(st.text(max_size=8), st.integers() | st.text(max_size=8), max_size=4))
        return encode({**{k: v for k, v in junk.items() if k != "frame"}, "type": "frame"}, payload)
    log = draw(st.sampled_from(["odometry", "imu"]))
    rows = [list(r) for r in header[log]] or [[header["t_s"]] + [0.0] * (2 if log == "odometry" else 6)]
    row, column = draw(st.integers(0, len(rows) - 1)), draw(st.integers(0, len(rows[0]) - 1))
    rows[row][column] = draw(BAD_NUMBERS)
    return encode({**header, log: rows}, payload)


def test_serve_refuses_fuzzed_messages_and_then_answers_as_opal_run(walk, tmp_path: Path):
    workdir, logs = tmp_path / "serve", tmp_path / "logs"
    workdir.mkdir()
    logs.mkdir()
    server = ServeProcess(workdir, walk["clip"] / "calibration.yaml", logs, fresh=True)
    requests = walk["requests"]
    served = [server.ask(requests[0])["report"]]
    start_mb = _mb(server.process.pid, "VmRSS")

    @FUZZ
    @given(message=refused_messages(requests[1]))
    def refused(message: bytes) -> None:
        reply = server.ask(message, shut=True)
        assert reply["type"] in ("error", "closed"), reply
        assert reply.get("code", 20) == 20 and reply["closed"], reply

    refused()
    assert server.alive()
    _assert_memory_unchanged(server, 1, 0)
    served.append(server.ask(requests[1])["report"])
    assert _mb(server.process.pid, "VmRSS") - start_mb < RSS_MARGIN_MB
    assert server.stop() == 0
    assert compare_reports(served, walk["expected"][:2]) == []


def test_a_torn_or_poisoned_checkpoint_stops_serve_with_one_line(walk, tmp_path: Path):
    calibration = walk["clip"] / "calibration.yaml"
    state = tmp_path / "serve.state.json"
    for text in (
        '{"format": "opal-checkpoint/1", "tracker": {',
        '{"format": "opal-checkpoint/1", "extra": {"last_t_s": NaN}}',
    ):
        state.write_text(text)
        result = subprocess.run(
            [
                sys.executable,
                "-m",
                "opal.app.cli",
                "serve",
                "--calibration",
                str(calibration),
                "--port",
                "0",
                "--state",
                str(state),
            ],
            capture_output=True,
            text=True,
            timeout=60,
        )
        lines = result.stderr.strip().splitlines()
        assert result.returncode == 2 and len(lines) == 1, result.stderr
        assert "serve.state.json: cannot resume from this checkpoint" in lines[0] and "Traceback" not in result.stderr
