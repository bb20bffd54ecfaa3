"""``opal serve``: the on-rover loop behind a TCP socket, for the rover's master program.

One client at a time (a second is refused with a "refused" reply); each frame request is
detected, tracked and mapped exactly as ``opal run`` does a clip's frame, and answered with
the same report. The memory (tracks, loop state, odometry) is checkpointed after every
``serve.checkpoint_every_frames`` frames (every frame by default) before the reply goes out, on a
``save`` request and at shutdown, and reloaded at start, so a restart by the master program
loses no frame it was answered for. Protocol: :mod:`opal.app.protocol`.

Nothing a sender does takes the service down or changes its memory by halves: every request is
checked whole (sizes, depth, numbers against the rover's physics, order against the memory)
before anything changes, and a frame request applies all its changes (odometry, tracks, loop
state, counters, checkpoint) or none of them, whatever goes wrong. A message that fails in any
way gets an error reply and its connection is closed; the loop goes on with the next client.
"""

from __future__ import annotations

import copy
import dataclasses
import logging
import selectors
import socket
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mapping.odometry import Odometry
from mapping.odometry_state import OdometryState
from opal import __version__
from opal.app.config import Config
from opal.app.protocol import (
    ConnectionClosed,
    FrameRequest,
    ProtocolError,
    decode_pair,
    encode,
    parse_frame,
    read_message,
)
from opal.app.runtime import Runtime, RuntimeState
from opal.calibration import StereoCalibration
from opal.clip import frame_rows_problem, log_rows_problem
from opal.status import InputError, StatusCode
from tracking.state import TrackerSnapshot, restore_tracker, snapshot_tracker

log = logging.getLogger(__name__)
LOGS = ("odometry", "imu")  # a request's rows: legs (t, left, right), IMU (t, gyro xyz, accel xyz)
LOG_WIDTH = {"odometry": 3, "imu": 7}
MAX_MESSAGE_CHARS = 300  # of an error reply's message


@dataclass(frozen=True, slots=True)
class _Memory:
    """Everything a frame request may change, kept to put back if it fails."""

    tracker: TrackerSnapshot
    rocks: tuple
    state: RuntimeState
    odometry: Odometry
    frames: int
    last_t_s: float | None
    last_rows: dict[str, np.ndarray | None]
    turns: tuple | None  # the camera's last frame (opal.visual_turn)


class Service:
    """The state behind the socket: a runtime and its odometry, fed one request at a time.

    Example:
        service = Service(calibration, config, state_path=Path("serve.state.json"))
        reply, keep_open = service.handle(header, payload)
    """

    def __init__(
        self,
        calibration: StereoCalibration,
        config: Config,
        *,
        state_path: Path | None,
        resume: bool = True,
        log_offset_s: float = 0.0,
    ) -> None:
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
        self.last_rows: dict[str, np.ndarray | None] = dict.fromkeys(LOGS)  # the last row accepted of each log

    def _load(self) -> None:
        """Reload the checkpoint, every field checked as strictly as a request's.

        Raises:
            ValueError: Naming the file and the problem (the service is left fresh).
        """
        limits = self.config.limits
        try:
            extra = self.runtime.load(self.state_path)
            odometry = Odometry(
                self.config.odometry, OdometryState.from_dict(extra["odometry"]), log_offset_s=self.log_offset_s
            )
            frames, last_t_s = extra["frames"], extra["last_t_s"]
            if isinstance(frames, bool) or not isinstance(frames, int) or frames < 0:
                raise ValueError("frames must be a whole number >= 0")
            if last_t_s is not None and (
                isinstance(last_t_s, bool)
                or not isinstance(last_t_s, int | float)
                or not abs(last_t_s) <= limits.max_clock_s
            ):
                raise ValueError(f"last_t_s must be a time within the clock's {limits.max_clock_s:g} s")
            last_rows = {}
            for name in LOGS:
                row = extra.get("last_rows", {}).get(name)
                if row is not None:
                    try:
                        row = np.array(row, dtype=np.float64)
                    except (ValueError, TypeError, OverflowError):
                        row = np.full(0, np.nan)
                    if row.shape != (LOG_WIDTH[name],) or not np.all(np.isfinite(row)):
                        raise ValueError(f"last_rows.{name} must be {LOG_WIDTH[name]} finite numbers")
                    problem = log_rows_problem(name, row[None], previous=None, limits=limits)
                    if problem is not None:
                        raise ValueError(f"last_rows.{name}: {problem[1]}")
                last_rows[name] = row
        except InputError as exc:
            self._fresh()
            raise ValueError(
                f"{self.state_path}: cannot resume from this checkpoint ({exc.problem}); "
                "move it away or start with --fresh"
            ) from None
        except (ValueError, KeyError, TypeError, AttributeError) as exc:
            self._fresh()
            raise ValueError(
                f"{self.state_path}: cannot resume from this checkpoint ({str(exc)[:200]}); "
                "move it away or start with --fresh"
            ) from None
        self.odometry, self.frames, self.last_rows = odometry, frames, last_rows
        self.last_t_s = None if last_t_s is None else float(last_t_s)
        self.resumed_frames = self.frames

    def save(self) -> Path | None:
        """Checkpoint the memory now (atomically); return where.

        Raises:
            ValueError: A value cannot be stored (NaN, infinity); the old checkpoint stays.
            OSError: The file cannot be written; the old checkpoint stays.
        """
        if self.state_path is None:
            return None
        rows = {name: None if row is None else row.tolist() for name, row in self.last_rows.items()}
        self.runtime.save(
            self.state_path,
            odometry=self.odometry.state.to_dict(),
            frames=self.frames,
            last_t_s=self.last_t_s,
            last_rows=rows,
        )
        return self.state_path

    def handle(self, header: dict[str, Any], payload: bytes) -> tuple[dict[str, Any], bool]:
        """Answer one request; return the reply and whether the connection stays open.

        Never raises: a malformed or implausible request gets an error reply with code 20, an
        internal failure one with code 30; either way the memory is as it was before the
        request, and the connection is to be closed.
        """
        try:
            kind = header.get("type") if isinstance(header, dict) else None
            if kind == "frame":
                return self._frame(header, payload), True
            if kind == "status":
                return self.status(), True
            if kind == "reset":
                self._reset()
                return {"type": "reset"}, True
            if kind == "save":
                return {"type": "saved", "path": str(self.save())}, True
            raise ProtocolError(f"unknown request type {str(kind)[:20]!r}")
        except ProtocolError as exc:
            return error_reply(exc.code, str(exc)), False
        except Exception as exc:  # the master program must get an answer, not a dead socket
            log.exception(
                "internal error on a request of type %.20r", header.get("type") if isinstance(header, dict) else None
            )
            return internal_error_reply(exc), False

    def _reset(self) -> None:
        before = self._remember()
        try:
            self._fresh()
            self.save()
        except BaseException:
            self._restore(before)
            raise

    def _frame(self, header: dict[str, Any], payload: bytes) -> dict[str, Any]:
        request = parse_frame(header, payload)
        self._check_order(request)  # nothing has changed yet: a refused request leaves no trace
        pair = decode_pair(request, self.calibration.image_size)
        memory = self._remember()
        saving = False
        try:
            odometry = self.odometry
            legs, imu = request.legs_rows, request.imu_rows
            try:
                odometry.add_legs(legs[:, 0], legs[:, 1], legs[:, 2])
                odometry.add_imu(imu[:, 0], imu[:, 1:4], imu[:, 4:7])
                frame_pose = odometry.pose_at(request.t_s)
            except ValueError as exc:
                raise ProtocolError(str(exc)) from None
            report, _, _ = self.runtime.process(request.frame, request.t_s, pair, frame_pose, odometry)
            self.frames += 1
            self.last_t_s = request.t_s
            for name, rows in (("odometry", legs), ("imu", imu)):
                if rows.shape[0]:
                    self.last_rows[name] = rows[-1].copy()
            reply = {"type": "report", "report": report.to_dict()}
            encode(reply)  # a report that cannot be sent is not kept either
            if self.frames % self.config.serve.checkpoint_every_frames == 0:
                saving = True
                self.save()  # before the reply: a frame answered is a frame remembered
        except BaseException:
            self._restore(memory)
            if saving:  # the save may have renamed the new file in before it failed: put the old one back
                try:
                    self.save()
                except Exception:  # noqa: BLE001 - the reply says internal error either way
                    log.exception("the checkpoint could not be put back as it was")
            raise
        return reply

    def _check_order(self, request: FrameRequest) -> None:
        """Refuse a request the memory cannot follow: its frame and rows against the last ones.

        Raises:
            ProtocolError: Naming the field and the bound (``limits``).
        """
        limits = self.config.limits
        last_frame = self.runtime.state.last_frame
        previous = None if self.last_t_s is None or last_frame < 0 else (last_frame, self.last_t_s)
        problem = frame_rows_problem(
            np.array([request.frame]), np.array([request.t_s]), previous=previous, limits=limits
        )
        if problem is not None:
            hint = "; if the clock truly jumped, send reset" if "limits.max_frame_step_s" in problem[1] else ""
            raise ProtocolError(f"{problem[1]}{hint}")
        for name, rows in (("odometry", request.legs_rows), ("imu", request.imu_rows)):
            problem = log_rows_problem(name, rows, previous=self.last_rows[name], limits=limits)
            if problem is not None:
                raise ProtocolError(f"{name} row {problem[0]}: {problem[1]}")
            if rows.shape[0] and rows[-1, 0] + self.log_offset_s > request.t_s + limits.max_log_lead_s:
                raise ProtocolError(
                    f"{name} rows: t_s {rows[-1, 0]:.6g} (+ the log offset {self.log_offset_s:g} s) "
                    f"is more than {limits.max_log_lead_s:g} s after the frame's {request.t_s:.6g} "
                    "(limits.max_log_lead_s)"
                )

    def _remember(self) -> _Memory:
        runtime = self.runtime
        return _Memory(
            tracker=snapshot_tracker(runtime.tracker),
            rocks=runtime.map.rocks,
            state=dataclasses.replace(runtime.state),
            odometry=copy.deepcopy(self.odometry),
            frames=self.frames,
            last_t_s=self.last_t_s,
            last_rows={k: None if v is None else v.copy() for k, v in self.last_rows.items()},
            turns=None if runtime.turns is None else runtime.turns.snapshot(),
        )

    def _restore(self, memory: _Memory) -> None:
        runtime = self.runtime
        restore_tracker(runtime.tracker, memory.tracker)
        runtime.map.rocks = memory.rocks
        runtime.state = dataclasses.replace(memory.state)
        self.odometry = copy.deepcopy(memory.odometry)
        if runtime.turns is not None:
            runtime.turns.put_back(memory.turns)
        self.frames, self.last_t_s = memory.frames, memory.last_t_s
        self.last_rows = {k: None if v is None else v.copy() for k, v in memory.last_rows.items()}

    def status(self) -> dict[str, Any]:
        """The service's state, for a ``status`` request.

        The service's state, for a ``status`` request. After a restart ``last_frame`` is the
        last frame the memory holds: the master program sends from the one after it.
        """
        tracks = self.runtime.tracker.tracks
        return {
            "type": "status",
            "version": __version__,
            "frames": self.frames,
            "resumed_frames": self.resumed_frames,
            "last_frame": self.runtime.state.last_frame,
            "last_t_s": self.last_t_s,
            "zone": self.runtime.state.zone,
            "tracks": len(tracks),
            "confirmed": sum(t.state.value != "tentative" for t in tracks),
            "uptime_s": round(time.monotonic() - self.started, 1),
            "state_path": None if self.state_path is None else str(self.state_path),
        }


def error_reply(code: StatusCode, message: str) -> dict[str, Any]:
    """An error reply (its message bounded)."""
    return {"type": "error", "code": int(code), "message": message[:MAX_MESSAGE_CHARS]}


def internal_error_reply(exc: BaseException) -> dict[str, Any]:
    """The code-30 reply to an exception nobody expected."""
    return error_reply(StatusCode.INTERNAL_ERROR, f"internal error: {type(exc).__name__}: {str(exc)[:200]}")


def listen(host: str, port: int) -> socket.socket:
    """A listening TCP socket (port 0: any free port; read it from ``getsockname()``)."""
    listener = socket.create_server((host, port), reuse_port=False, backlog=4)
    return listener


def serve(service: Service, listener: socket.socket, *, stop: threading.Event | None = None) -> None:
    """Serve one client at a time until ``stop`` is set; save the memory on the way out.

    Whatever happens while one message is read, handled or answered, that client gets an error
    reply (when it can still take one) and is closed, and the loop goes on.
    """
    config = service.config.serve
    stop = stop or threading.Event()
    selector = selectors.DefaultSelector()
    listener.setblocking(False)
    selector.register(listener, selectors.EVENT_READ)
    client: socket.socket | None = None
    last_heard = time.monotonic()

    def drop(conn: socket.socket) -> None:
        nonlocal client
        try:
            selector.unregister(conn)
        except (KeyError, ValueError):
            pass
        conn.close()
        client = None

    try:
        while not stop.is_set():
            for key, _ in selector.select(timeout=0.2):
                if key.fileobj is listener:
                    try:
                        conn, peer = listener.accept()
                    except OSError:  # gone before it was accepted, or no file descriptor left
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
                    header, payload = read_message(
                        conn,
                        max_header_bytes=config.max_header_bytes,
                        max_message_bytes=config.max_message_bytes,
                        timeout_s=config.read_timeout_s,
                        max_depth=service.config.limits.max_nesting,
                    )
                    reply, keep_open = service.handle(header, payload)
                except ConnectionClosed:
                    drop(conn)
                    continue
                except ProtocolError as exc:
                    reply, keep_open = error_reply(exc.code, str(exc)), False
                except Exception as exc:  # whatever one message does, the service goes on
                    log.exception("internal error on a message")
                    reply, keep_open = internal_error_reply(exc), False
                last_heard = time.monotonic()
                try:
                    conn.settimeout(config.read_timeout_s)  # a client that does not read is not waited for
                    _send(conn, reply)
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


def _send(conn: socket.socket, reply: dict[str, Any]) -> None:
    try:
        message = encode(reply)
    except (ValueError, TypeError) as exc:  # never, after the frame's own check: but never a dead loop
        message = encode(internal_error_reply(exc))
    conn.sendall(message)


def _refuse(conn: socket.socket) -> None:
    try:
        conn.settimeout(1.0)
        _send(conn, {"type": "refused", "message": "busy: another client is connected (one at a time)"})
    except OSError:
        pass
    finally:
        conn.close()
