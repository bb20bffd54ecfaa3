"""``opal serve``: the on-rover loop behind a TCP socket, for the rover's master program.

One client at a time (a second is refused with a "refused" reply); each frame request is
detected, tracked and mapped exactly as ``opal run`` does a clip's frame, and answered with
the same report. The memory (tracks, loop state, odometry) is checkpointed every
``map.checkpoint_every_frames`` frames, on a ``save`` request and at shutdown, and reloaded at
start, so a restart by the master program loses nothing. Protocol: :mod:`opal.app.protocol`.
"""

from __future__ import annotations

import logging
import selectors
import socket
import threading
import time
from pathlib import Path
from typing import Any

from mapping.odometry import Odometry, OdometryState
from opal import __version__
from opal.app.config import Config
from opal.app.protocol import (
    ConnectionClosed,
    ProtocolError,
    decode_pair,
    parse_frame,
    read_message,
    send_message,
)
from opal.app.runtime import Runtime
from opal.calibration import StereoCalibration
from opal.status import StatusCode

log = logging.getLogger(__name__)


class Service:
    """The state behind the socket: a runtime and its odometry, fed one request at a time.

    Example:
        service = Service(calibration, config, state_path=Path("serve.state.json"))
        reply, keep_open = service.handle(header, payload)
    """

    def __init__(self, calibration: StereoCalibration, config: Config, *, state_path: Path | None,
                 resume: bool = True, log_offset_s: float = 0.0) -> None:
        self.calibration = calibration
        self.config = config
        self.log_offset_s = log_offset_s  # added to the rows' times: the logs' clock on the camera's
        self.state_path = state_path
        self.started = time.monotonic()
        self.resumed_frames = 0
        self._fresh()
        if resume and state_path is not None and state_path.exists():
            self._load()

    def _fresh(self) -> None:
        self.runtime = Runtime(self.calibration, self.config)
        self.odometry = Odometry(self.config.odometry, log_offset_s=self.log_offset_s)
        self.frames = 0
        self.last_t_s: float | None = None

    def _load(self) -> None:
        try:
            extra = self.runtime.load(self.state_path)
            self.odometry = Odometry(self.config.odometry, OdometryState.from_dict(extra["odometry"]),
                                     log_offset_s=self.log_offset_s)
            self.frames = int(extra["frames"])
            self.last_t_s = None if extra["last_t_s"] is None else float(extra["last_t_s"])
        except (ValueError, KeyError, TypeError) as exc:
            raise ValueError(f"{self.state_path}: cannot resume from this checkpoint ({exc}); "
                             "move it away or start with --fresh") from None
        self.resumed_frames = self.frames

    def save(self) -> Path | None:
        """Checkpoint the memory now (atomically); return where."""
        if self.state_path is None:
            return None
        self.runtime.save(self.state_path, odometry=self.odometry.state.to_dict(), frames=self.frames,
                          last_t_s=self.last_t_s)
        return self.state_path

    def handle(self, header: dict[str, Any], payload: bytes) -> tuple[dict[str, Any], bool]:
        """Answer one request; return the reply and whether the connection stays open.

        Never raises: a malformed request gets an error reply (code 20, close), an internal
        failure an error reply with code 30 (the connection stays open).
        """
        try:
            kind = header.get("type") if isinstance(header, dict) else None
            if kind == "frame":
                return {"type": "report", "report": self._frame(header, payload)}, True
            if kind == "status":
                return self.status(), True
            if kind == "reset":
                self._fresh()
                self.save()
                return {"type": "reset"}, True
            if kind == "save":
                return {"type": "saved", "path": str(self.save())}, True
            raise ProtocolError(f"unknown request type {kind!r}")
        except ProtocolError as exc:
            return error_reply(exc.code, str(exc)), False
        except Exception as exc:  # the master program must get an answer, not a dead socket
            log.exception("internal error on a request %.200r", header)
            return error_reply(StatusCode.INTERNAL_ERROR, f"internal error: {type(exc).__name__}: {exc}"), True

    def _frame(self, header: dict[str, Any], payload: bytes) -> dict[str, Any]:
        request = parse_frame(header, payload)
        if self.last_t_s is not None and request.t_s <= self.last_t_s:
            raise ProtocolError(f"t_s {request.t_s} does not follow the last frame's {self.last_t_s}")
        odometry = self.odometry
        before = odometry.state.legs_rows, odometry.state.imu_rows
        try:  # all or nothing: rejected rows leave the odometry as it was
            legs, imu = request.legs_rows, request.imu_rows
            odometry.add_legs(legs[:, 0], legs[:, 1], legs[:, 2])
            odometry.add_imu(imu[:, 0], imu[:, 1:4], imu[:, 4:7])
            frame_pose = odometry.pose_at(request.t_s)
        except ValueError as exc:
            odometry.state.legs_rows, odometry.state.imu_rows = before
            raise ProtocolError(str(exc)) from None
        pair = decode_pair(request, self.calibration.image_size)
        report, _ = self.runtime.process(request.frame, request.t_s, pair, frame_pose)
        self.frames += 1
        self.last_t_s = request.t_s
        if self.frames % self.config.map.checkpoint_every_frames == 0:
            self.save()
        return report

    def status(self) -> dict[str, Any]:
        """The service's state, for a ``status`` request."""
        tracks = self.runtime.tracker.tracks
        return {"type": "status", "version": __version__, "frames": self.frames,
                "resumed_frames": self.resumed_frames, "last_frame": self.runtime.state.last_frame,
                "zone": self.runtime.state.zone, "tracks": len(tracks),
                "confirmed": sum(t.state.value != "tentative" for t in tracks),
                "uptime_s": round(time.monotonic() - self.started, 1),
                "state_path": None if self.state_path is None else str(self.state_path)}


def error_reply(code: StatusCode, message: str) -> dict[str, Any]:
    """An error reply."""
    return {"type": "error", "code": int(code), "message": message}


def listen(host: str, port: int) -> socket.socket:
    """A listening TCP socket (port 0: any free port; read it from ``getsockname()``)."""
    listener = socket.create_server((host, port), reuse_port=False, backlog=4)
    return listener


def serve(service: Service, listener: socket.socket, *, stop: threading.Event | None = None) -> None:
    """Serve one client at a time until ``stop`` is set; save the memory on the way out."""
    config = service.config.serve
    stop = stop or threading.Event()
    selector = selectors.DefaultSelector()
    listener.setblocking(False)
    selector.register(listener, selectors.EVENT_READ)
    client: socket.socket | None = None
    last_heard = time.monotonic()

    def drop(conn: socket.socket) -> None:
        nonlocal client
        selector.unregister(conn)
        conn.close()
        client = None

    try:
        while not stop.is_set():
            for key, _ in selector.select(timeout=0.2):
                if key.fileobj is listener:
                    try:
                        conn, peer = listener.accept()
                    except BlockingIOError:
                        continue
                    if client is not None:
                        _refuse(conn)
                        continue
                    log.info("client %s connected", peer)
                    conn.setblocking(True)
                    conn.settimeout(config.read_timeout_s)
                    client, last_heard = conn, time.monotonic()
                    selector.register(conn, selectors.EVENT_READ)
                    continue
                conn = key.fileobj
                try:
                    header, payload = read_message(conn, max_header_bytes=config.max_header_bytes,
                                                   max_message_bytes=config.max_message_bytes)
                    reply, keep_open = service.handle(header, payload)
                except ConnectionClosed:
                    drop(conn)
                    continue
                except ProtocolError as exc:
                    reply, keep_open = error_reply(exc.code, str(exc)), False
                last_heard = time.monotonic()
                try:
                    send_message(conn, reply)
                except OSError:
                    keep_open = False
                if not keep_open:
                    drop(conn)
            if client is not None and config.idle_timeout_s and time.monotonic() - last_heard > config.idle_timeout_s:
                log.info("client silent for %.0f s: disconnected", config.idle_timeout_s)
                drop(client)
    finally:
        if client is not None:
            drop(client)
        selector.close()
        service.save()


def _refuse(conn: socket.socket) -> None:
    try:
        conn.settimeout(1.0)
        send_message(conn, {"type": "refused", "message": "busy: another client is connected (one at a time)"})
    except OSError:
        pass
    finally:
        conn.close()


SELFTEST_SCENARIO = "two_rocks_in_line"
SELFTEST_FAULTS = ("sky_glitch@3", "drop@5", "corrupt@7", "odometry_gap@9")
IGNORED = ("timing_ms",)  # differs run to run


def compare_reports(served: list[dict[str, Any]], run: list[dict[str, Any]]) -> list[str]:
    """Where the served reports differ from ``opal run``'s (timings aside; for a bad frame the
    message names a file in one and the request in the other, so only its code is compared)."""
    problems = []
    if len(served) != len(run):
        problems.append(f"{len(served)} replies for {len(run)} frames")
    for got, want in zip(served, run):
        keys = set(got) | set(want)
        for key in sorted(keys - set(IGNORED)):
            if key == "message" and want.get("code") == int(StatusCode.BAD_FRAME) == got.get("code"):
                continue
            if got.get(key) != want.get(key):
                problems.append(f"frame {want.get('frame')}: {key} {got.get(key)!r} != {want.get(key)!r}")
    return problems


def selftest(config: Config, clip: Path | None = None, *, workdir: Path, progress=None) -> list[str]:
    """Stream a clip through a real server on loopback and compare with ``opal run``.

    Without ``clip``, renders a short synth clip with faults into ``workdir``. Returns the
    differences (none: passed).
    """
    import json

    from opal.app.client import Client, stream_clip
    from opal.app.runtime import run_clip
    from opal.clip import open_clip

    if clip is None:
        from opal.synth.generate import SynthSettings, synthesize_clip

        clip = workdir / "selftest-clip"
        synthesize_clip(SELFTEST_SCENARIO, clip, SynthSettings(frames=12, faults=SELFTEST_FAULTS),
                        camera=config.camera, synth=config.synth, zones=config.zones,
                        obstacle_height_m=config.classify.obstacle_height_m, overwrite=True)
    report = workdir / "selftest-run.jsonl"
    run_clip(clip, config, report)
    expected = [json.loads(line) for line in report.read_text(encoding="utf-8").splitlines()]
    with open_clip(clip) as opened:
        calibration = opened.calibration
    service = Service(calibration, config, state_path=workdir / "selftest-serve.state.json", resume=False)
    listener = listen("127.0.0.1", 0)
    port = listener.getsockname()[1]
    stop = threading.Event()
    thread = threading.Thread(target=serve, args=(service, listener), kwargs={"stop": stop}, daemon=True)
    thread.start()
    served = []
    try:
        with Client("127.0.0.1", port) as client:
            for reply in stream_clip(client, clip):
                if reply.get("type") != "report":
                    served.append({"frame": None, "reply": reply})
                else:
                    served.append(reply["report"])
                if progress is not None:
                    progress(len(served), len(expected))
    finally:
        stop.set()
        thread.join(timeout=30)
        listener.close()
    return compare_reports(served, expected)
