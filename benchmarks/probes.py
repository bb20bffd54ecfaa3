"""The probes of issue 26, from outside, as an attacker or a broken master program would.

Usage: .venv/bin/python benchmarks/probes.py [--only NAME ...] [--list] [--json OUT]

Each probe starts its own `opal serve` (loopback, a free port) or `opal run` / `opal inspect` in
a fresh process, sends or writes one kind of bad input, and records what happened: the replies
(type, code, the message's start), whether the service is still alive and answers a valid frame
afterwards, and the peak memory: for a server its VmHWM (peak RSS) and VmRSS after, for a
command the child's ru_maxrss. Every loop is bounded; commands run under a 10 GB address-space
cap and a time limit, so a probe that would eat the machine stops with a MemoryError instead.
It uses only the public wire format and the command line, so it runs against any version.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the hostile inputs live with the tests
from opal.app.config import load_config
from opal.app.protocol import REPLIES, encode, frame_message, read_message
from opal.calibration import ideal_calibration, save_calibration
from opal.clip import ClipInfo, ClipWriter, StereoLayout
from tests.robustness.attacks import (  # noqa: E402
    BILLION_LAUGHS,
    KILL_AT_FIRST_WRITE,
    billion_laughs_value,
    cached_png_bomb,
    deep_json,
)
from vocab.logs import ImuLog, OdometryLog

PYTHON = sys.executable
AS_CAP = 10 * 1024**3  # address-space cap of every child: a runaway probe fails instead of swapping
CONFIG = load_config()
SIZE = (CONFIG.camera.image_width_px, CONFIG.camera.image_height_px)


def _cap_memory() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (AS_CAP, AS_CAP))


def _proc_mb(pid: int, key: str) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith(key + ":"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


class Server:
    """`opal serve` in a child process on a free loopback port."""

    def __init__(self, tmp: Path, *sets: str, state: Path | None = None, fresh: bool = True) -> None:
        self.tmp = tmp
        self.state = state or tmp / "serve.state.json"
        calibration = tmp / "calibration.yaml"
        if not calibration.exists():
            save_calibration(ideal_calibration(CONFIG.camera), calibration)
        args = [
            PYTHON,
            "-m",
            "opal.app.cli",
            "serve",
            "--calibration",
            str(calibration),
            "--port",
            "0",
            "--state",
            str(self.state),
        ]
        if fresh:
            args.append("--fresh")
        for text in sets:
            args += ["--set", text]
        self.stderr = open(tmp / f"serve-{time.monotonic_ns()}.err", "w+")  # noqa: SIM115
        self.process = subprocess.Popen(
            args, stdout=subprocess.PIPE, stderr=self.stderr, text=True, preexec_fn=_cap_memory
        )
        line = self.process.stdout.readline()
        if "listening on" not in line:
            self.process.wait(timeout=30)
            raise RuntimeError(f"serve did not start: {line!r} {self.stderr_tail()}")
        self.port = int(line.split("listening on ")[1].split(";")[0].split(",")[0].rsplit(":", 1)[1])

    def alive(self) -> bool:
        try:
            self.process.wait(timeout=1.0)  # a dying server has a second to go
        except subprocess.TimeoutExpired:
            return True
        return False

    def peak_mb(self) -> float | None:
        return _proc_mb(self.process.pid, "VmHWM")

    def rss_mb(self) -> float | None:
        return _proc_mb(self.process.pid, "VmRSS")

    def stderr_tail(self) -> str:
        self.stderr.flush()
        self.stderr.seek(0)
        lines = [line for line in self.stderr.read().splitlines() if line.strip()]
        return lines[-1][:160] if lines else ""

    def terminate(self) -> int | None:
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        return self.process.returncode

    def kill(self) -> None:
        if self.process.poll() is None:
            os.kill(self.process.pid, signal.SIGKILL)
            self.process.wait()


def ask(port: int, message: bytes, timeout_s: float = 120.0) -> dict:
    """Send one message on a new connection; return the reply (or what went wrong)."""
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=timeout_s) as sock:
            sock.sendall(message)
            header, _ = read_message(sock, max_header_bytes=1 << 26, max_message_bytes=1 << 26, types=REPLIES)
            return header
    except Exception as exc:  # a dead server is a result here
        return {"type": "no reply", "message": f"{type(exc).__name__}: {exc}"}


def short(reply: dict) -> str:
    if reply.get("type") == "report":
        report = reply["report"]
        return f"report code {report['code']}"
    code = f" {reply['code']}" if "code" in reply else ""
    return f"{reply.get('type')}{code}: {str(reply.get('message', ''))[:90]}"


_PNG: bytes | None = None


def valid_png() -> bytes:
    global _PNG
    if _PNG is None:
        image = np.random.default_rng(0).integers(0, 256, SIZE[::-1], dtype=np.uint8)
        _PNG = cv2.imencode(".png", image)[1].tobytes()
    return _PNG


def frame(number: int, t_s: float, **rows) -> bytes:
    return frame_message(number, t_s, valid_png(), valid_png(), **rows)


def next_valid(server: Server, number: int, t_s: float) -> str:
    return short(ask(server.port, frame(number, t_s)))


def run_command(args: list[str], timeout_s: float = 180.0) -> dict:
    """Run an opal command in a child; its exit code, last stderr line, time and peak RSS."""
    start = time.perf_counter()
    with tempfile.TemporaryFile("w+") as err, tempfile.TemporaryFile("w+") as out:
        process = subprocess.Popen(
            [PYTHON, "-m", "opal.app.cli", *args], stdout=out, stderr=err, preexec_fn=_cap_memory
        )
        deadline = start + timeout_s
        status = usage = None
        while time.perf_counter() < deadline:
            pid, status, usage = os.wait4(process.pid, os.WNOHANG)
            if pid:
                break
            time.sleep(0.05)
        else:
            process.kill()
            _, status, usage = os.wait4(process.pid, 0)
            process.returncode = None
        err.seek(0)
        text = err.read()
        out.seek(0)
        printed = [line for line in out.read().splitlines() if "UNUSABLE" in line or "error" in line]
    lines = [line for line in text.splitlines() if line.strip()]
    code = os.waitstatus_to_exitcode(status) if process.returncode is not None or status is not None else None
    return {
        "exit": code if time.perf_counter() < deadline else f"killed after {timeout_s:.0f} s (hung)",
        "time_s": round(time.perf_counter() - start, 1),
        "peak_mb": round(usage.ru_maxrss / 1024.0, 1),
        "traceback": "Traceback" in text,
        "stderr": lines[-1][:200] if lines else "",
        "stdout_problem": printed[-1][:200] if printed else "",
    }


def small_clip(path: Path, frames: int = 12, legs=None) -> Path:
    """A small clip (64 x 48, random texture) with logs covering it."""
    size = (64, 48)
    camera = CONFIG.camera
    from dataclasses import replace

    calibration = ideal_calibration(replace(camera, image_width_px=size[0], image_height_px=size[1]))
    rng = np.random.default_rng(0)
    info = ClipInfo(name="probe", fps=2.0, image_size=size, stereo=StereoLayout.PAIRS)
    with ClipWriter(path, info, calibration, overwrite=True) as writer:
        for i in range(frames):
            images = rng.integers(0, 256, (2, size[1], size[0]), dtype=np.uint8)
            writer.write_pair(i, 0.5 * i, images[0], images[1])
        t = np.arange(0, 0.5 * frames, 0.05)
        left = 0.3 * t if legs is None else legs(t)
        writer.write_odometry(OdometryLog(t_s=t, left_rev=left, right_rev=0.3 * t))
        writer.write_imu(
            ImuLog(t_s=t, gyro_rad_s=np.zeros((t.size, 3)), accel_m_s2=np.tile([0.0, 0.0, 1.62], (t.size, 1)))
        )
    return path


# -- the probes -------------------------------------------------------------------------------


def probe_deep_json(tmp: Path) -> dict:
    server = Server(tmp)
    body = deep_json(100_000)
    reply = ask(server.port, struct.pack("!II", len(body), 0) + body)
    alive = server.alive()
    result = {
        "reply": short(reply),
        "alive": alive,
        "peak_mb": server.peak_mb(),
        "next_valid": next_valid(server, 0, 1.0) if alive else None,
        "stderr": server.stderr_tail() if not alive else "",
    }
    server.terminate()
    return result


def probe_nan_checkpoint(tmp: Path) -> dict:
    server = Server(tmp)
    ask(server.port, frame(0, 1.0))
    ask(server.port, encode({"type": "save"}))
    server.terminate()
    data = json.loads(server.state.read_text())
    data["tracker"]["tracks"].append(
        {
            "id": 99,
            "state": "confirmed",
            "x": [0.8, 0.0, 0.05],
            "P": np.diag([1e-4] * 3).tolist(),
            "born_frame": 0,
            "window": [],
            "misses": 0,
            "height_m": float("nan"),
            "width_m": 0.1,
            "box_px": None,
            "in_view": True,
            "pending_s": 0.0,
            "view_xy": [1.0, 0.0],
            "stats": {
                "born_t_s": 0.0,
                "last_hit_t_s": 1.0,
                "hits": 5,
                "expected_misses": 0,
                "unseen_frames": 0,
                "nis": [],
            },
        }
    )
    data["tracker"]["next_id"] = 100
    server.state.write_text(json.dumps(data))  # NaN is written as NaN, as Python's json does
    try:
        server = Server(tmp, fresh=False)
    except RuntimeError as exc:
        return {"start": f"refused to start: {str(exc)[-200:]}", "alive": False}
    reply = ask(server.port, frame(1, 2.0))
    alive = server.alive()
    result = {"start": "started", "reply": short(reply), "alive": alive, "stderr": server.stderr_tail()}
    server.terminate()
    result["state_has_nan"] = "NaN" in server.state.read_text()
    return result


def probe_png_bomb(tmp: Path, colour: bool, repeats: int) -> dict:
    bomb = cached_png_bomb(tmp / f"bomb-{'bgr' if colour else 'gray'}.png", 30000, 30000, colour=colour)
    server = Server(tmp)
    start_mb = server.rss_mb()
    replies, kept = [], []
    for i in range(repeats):
        message = frame_message(i, 1.0 + i, bomb, bomb)
        started = time.perf_counter()
        replies.append(short(ask(server.port, message, timeout_s=300)) + f" in {time.perf_counter() - started:.1f} s")
        kept.append(server.rss_mb())
    alive = server.alive()
    result = {
        "wire_mb": round(2 * len(bomb) / 1e6, 2),
        "replies": replies,
        "start_mb": start_mb,
        "peak_mb": server.peak_mb(),
        "rss_after_each_mb": kept,
        "alive": alive,
        "next_valid": next_valid(server, repeats, 1.0 + repeats) if alive else None,
    }
    server.terminate()
    return result


def probe_slowloris(tmp: Path) -> dict:
    server = Server(tmp, "serve.read_timeout_s=1.0")
    message = encode({"type": "status"})
    events: dict[str, object] = {}
    start = time.monotonic()

    def slow() -> None:
        with socket.create_connection(("127.0.0.1", server.port), timeout=15) as sock:
            sock.settimeout(0.5)
            for byte in message[:16]:  # one byte every 0.5 s, at most 8 s
                try:
                    sock.sendall(bytes([byte]))
                    data = sock.recv(1 << 16)
                    if data or data == b"":
                        events["slow_answered_s"] = round(time.monotonic() - start, 1)
                        return
                except TimeoutError:
                    continue
                except OSError:
                    events["slow_answered_s"] = round(time.monotonic() - start, 1)
                    return
            events["slow_dripped_s"] = round(time.monotonic() - start, 1)

    thread = threading.Thread(target=slow)
    thread.start()
    time.sleep(0.5)
    served = None
    while time.monotonic() - start < 12:
        reply = ask(server.port, encode({"type": "status"}), timeout_s=3)
        if reply.get("type") == "status":
            served = round(time.monotonic() - start, 1)
            break
        time.sleep(0.25)
    thread.join()
    result = {"second_client_served_after_s": served, **events, "alive": server.alive()}
    server.terminate()
    return result


def _poison(tmp: Path, bad: bytes, rows_before: dict, later: list[bytes]) -> dict:
    server = Server(tmp)
    replies = [short(ask(server.port, frame(0, 1.0, **rows_before))), short(ask(server.port, bad))]
    replies += [short(ask(server.port, message)) for message in later]
    alive = server.alive()
    server.terminate()
    server2 = Server(tmp, fresh=False)  # the state saved at SIGTERM, reloaded
    after_restart = short(ask(server2.port, frame(10, 20.0)))
    server2.terminate()
    return {"replies": replies, "alive": alive, "after_sigterm_restart": after_restart}


def probe_time_1e150(tmp: Path) -> dict:
    return _poison(tmp, frame(1, 1e150), {}, [frame(2, 3.0), frame(3, 4.0)])


def probe_row_time_1e300(tmp: Path) -> dict:
    legs = {
        "legs_rows": [[0.5, 0.0, 0.0], [1.0, 0.0, 0.0]],
        "imu_rows": [[0.5, 0, 0, 0, 0, 0, 1.62], [1.0, 0, 0, 0, 0, 0, 1.62]],
    }
    return _poison(
        tmp,
        frame(1, 2.0, legs_rows=[[1e300, 0.0, 0.0]]),
        legs,
        [frame(2, 3.0, legs_rows=[[2.5, 0.0, 0.0]]), frame(3, 4.0, legs_rows=[[3.5, 0.0, 0.0]])],
    )


def probe_revolutions_1e300(tmp: Path) -> dict:
    legs = {
        "legs_rows": [[0.5, 0.0, 0.0], [1.0, 0.0, 0.0]],
        "imu_rows": [[0.5, 0, 0, 0, 0, 0, 1.62], [1.0, 0, 0, 0, 0, 0, 1.62]],
    }
    return _poison(
        tmp,
        frame(1, 2.0, legs_rows=[[1.5, 1e300, 1e300]]),
        legs,
        [frame(2, 3.0, legs_rows=[[2.5, 0.0, 0.0]]), frame(3, 4.0, legs_rows=[[3.5, 0.0, 0.0]])],
    )


def probe_revolutions_csv(tmp: Path) -> dict:
    clip = small_clip(tmp / "clip", legs=lambda t: np.where(np.arange(t.size) == 20, 1e300, 0.3 * t))
    return run_command(["run", str(clip), "--report", str(tmp / "report.jsonl"), "--quiet"])


def probe_frames_backwards(tmp: Path) -> dict:
    server = Server(tmp)
    replies = [short(ask(server.port, frame(5, 1.0))), short(ask(server.port, frame(3, 2.0)))]
    result = {"replies": replies, "alive": server.alive()}
    server.terminate()
    return result


def probe_resume_kill(tmp: Path) -> dict:
    clip = small_clip(tmp / "clip")
    out = tmp / "out"
    out.mkdir()
    report = out / "report.jsonl"
    first = run_command(["run", str(clip), "--report", str(report), "--quiet"])
    lines_before = len(report.read_text().splitlines())
    killer = tmp / "kill_at_first_write.py"
    killer.write_text(KILL_AT_FIRST_WRITE)
    killed = subprocess.run(
        [PYTHON, str(killer), str(out), "run", str(clip), "--report", str(report), "--quiet", "--resume"],
        capture_output=True,
        text=True,
    )
    lines_after_kill = len(report.read_text().splitlines()) if report.exists() else 0
    again = run_command(["run", str(clip), "--report", str(report), "--quiet", "--resume"])
    frames = [json.loads(line)["frame"] for line in report.read_text().splitlines()]
    missing = sorted(set(range(12)) - set(frames))
    return {
        "first_run_exit": first["exit"],
        "lines": lines_before,
        "killed_resume": f"signal {-killed.returncode}" if killed.returncode < 0 else f"exit {killed.returncode}",
        "lines_after_kill": lines_after_kill,
        "next_resume_exit": again["exit"],
        "frames_missing": missing,
    }


def probe_torn_checkpoint_run(tmp: Path) -> dict:
    clip = small_clip(tmp / "clip")
    report = tmp / "report.jsonl"
    run_command(["run", str(clip), "--report", str(report), "--quiet"])
    state = tmp / "report.jsonl.state.json"
    state.write_bytes(state.read_bytes()[: state.stat().st_size // 2])
    return run_command(["run", str(clip), "--report", str(report), "--quiet", "--resume"])


def probe_serve_sigkill(tmp: Path) -> dict:
    server = Server(tmp)
    replies = [ask(server.port, frame(i, 1.0 + i)) for i in range(15)]
    server.kill()
    server = Server(tmp, fresh=False)
    status = ask(server.port, encode({"type": "status"}))
    result = {
        "answered": sum(r.get("type") == "report" for r in replies),
        "status_after_restart": {k: status.get(k) for k in ("frames", "last_frame", "resumed_frames")},
    }
    server.terminate()
    return result


def probe_yaml_bomb_clip(tmp: Path) -> dict:
    clip = small_clip(tmp / "clip")
    (clip / "clip.yaml").write_text(
        BILLION_LAUGHS + "format: opal-clip/1\nname: *i\nfps: 2.0\nimage_size: [64, 48]\nstereo: pairs\n"
    )
    return run_command(["inspect", str(clip)])


def probe_yaml_bomb_calibration(tmp: Path) -> dict:
    clip = small_clip(tmp / "clip")
    with open(clip / "calibration.yaml", "a") as handle:  # the laughs where a number belongs
        handle.write(f"reprojection_error_px: {billion_laughs_value()}\n")
    return run_command(["inspect", str(clip)])


def probe_passwd_link(tmp: Path) -> dict:
    clip = small_clip(tmp / "clip")
    (clip / "frames.csv").unlink()
    (clip / "frames.csv").symlink_to("/etc/passwd")
    result = run_command(["inspect", str(clip)])
    first = Path("/etc/passwd").read_text().splitlines()[0]
    result["echoes_the_file"] = first.split(":")[0] in result["stderr"] and ":x:" in result["stderr"]
    return result


def probe_dev_zero(tmp: Path) -> dict:
    clip = small_clip(tmp / "clip")
    (clip / "clip.yaml").unlink()
    (clip / "clip.yaml").symlink_to("/dev/zero")
    return run_command(["inspect", str(clip)], timeout_s=120)


def probe_fifo(tmp: Path) -> dict:
    clip = small_clip(tmp / "clip")
    (clip / "frames.csv").unlink()
    os.mkfifo(clip / "frames.csv")
    return run_command(["inspect", str(clip)], timeout_s=10)


def probe_ten_million_rows(tmp: Path) -> dict:
    clip = small_clip(tmp / "clip")
    with open(clip / "frames.csv", "w") as handle:
        handle.write("frame,t_s\n")
        block = 100_000
        for start in range(0, 10_000_000, block):
            i = np.arange(start, start + block)
            handle.write("".join(f"{a},{b!r}\n" for a, b in zip(i.tolist(), (0.5 * i).tolist())))
    result = run_command(["inspect", str(clip)], timeout_s=240)
    result["file_mb"] = round((clip / "frames.csv").stat().st_size / 1e6, 1)
    return result


def probe_deep_truth(tmp: Path) -> dict:
    clip = small_clip(tmp / "clip")
    (clip / "truth.json").write_text("[" * 100_000 + "]" * 100_000)
    return run_command(["inspect", str(clip)])


PROBES = {
    "deep_json_header": probe_deep_json,
    "nan_checkpoint": probe_nan_checkpoint,
    "png_bomb_gray_x3": lambda tmp: probe_png_bomb(tmp, colour=False, repeats=3),
    "png_bomb_colour": lambda tmp: probe_png_bomb(tmp, colour=True, repeats=1),
    "slowloris": probe_slowloris,
    "frame_t_s_1e150": probe_time_1e150,
    "odometry_row_t_1e300": probe_row_time_1e300,
    "revolutions_1e300": probe_revolutions_1e300,
    "revolutions_1e300_in_odometry_csv": probe_revolutions_csv,
    "frames_backwards_serve": probe_frames_backwards,
    "resume_killed_while_rewriting": probe_resume_kill,
    "torn_checkpoint_run_resume": probe_torn_checkpoint_run,
    "serve_sigkill_between_checkpoints": probe_serve_sigkill,
    "billion_laughs_clip_yaml": probe_yaml_bomb_clip,
    "billion_laughs_calibration_yaml": probe_yaml_bomb_calibration,
    "frames_csv_linked_to_etc_passwd": probe_passwd_link,
    "clip_yaml_is_dev_zero": probe_dev_zero,
    "frames_csv_is_a_fifo": probe_fifo,
    "frames_csv_10_million_rows": probe_ten_million_rows,
    "truth_json_100000_deep": probe_deep_truth,
}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--only", nargs="*", help="probe names (default: all)")
    parser.add_argument("--list", action="store_true", help="list the probes")
    parser.add_argument("--json", type=Path, help="also write the results as JSON here")
    args = parser.parse_args()
    if args.list:
        print("\n".join(PROBES))
        return 0
    results = {}
    with tempfile.TemporaryDirectory(prefix="opal-probes-") as root:
        for name, probe in PROBES.items():
            if args.only and name not in args.only:
                continue
            tmp = Path(root) / name
            tmp.mkdir()
            started = time.perf_counter()
            try:
                results[name] = probe(tmp)
            except Exception as exc:  # a probe that breaks is reported, the others go on
                results[name] = {"probe failed": f"{type(exc).__name__}: {exc}"}
            results[name]["probe_s"] = round(time.perf_counter() - started, 1)
            print(f"{name}: {json.dumps(results[name])}", flush=True)
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
