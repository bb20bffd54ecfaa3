"""``opal serve``: the socket service for the rover's master program."""

from __future__ import annotations

import argparse
import math
import signal
import tempfile
import threading
from pathlib import Path

from opal.app.config import Config

EXAMPLE = """\
example:
  opal serve --calibration calibration.yaml                 # loopback, port 7460 (serve.port)
  opal serve --calibration calibration.yaml --port 0        # any free port, printed at start
  opal serve --selftest                                     # a synth clip through a real socket vs opal run

protocol: 8-byte prefix (header length, payload length: u32 big-endian), a JSON header, then the
payload; requests frame | status | reset | save (see README, "opal serve").
"""


def add_parser(sub: argparse._SubParsersAction, parents: list[argparse.ArgumentParser]) -> None:
    """Register the subcommand."""
    parser = sub.add_parser(
        "serve",
        parents=parents,
        help="serve frames over a TCP socket (the rover's master program)",
        description="Listen on a TCP socket (loopback by default) for stereo frames with the odometry "
        "and IMU rows since the last one; answer each with its report, as opal run does. "
        "One client at a time. The memory is checkpointed to --state and reloaded at start.",
        epilog=EXAMPLE,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--calibration", type=Path, help="calibration.yaml of the rover's cameras")
    parser.add_argument("--host", help="address to listen on (default serve.host: 127.0.0.1)")
    parser.add_argument("--port", type=int, help="port (default serve.port: 7460; 0: any free one)")
    parser.add_argument(
        "--state",
        type=Path,
        default=Path("opal-serve.state.json"),
        help="checkpoint of the memory (default ./opal-serve.state.json)",
    )
    parser.add_argument("--fresh", action="store_true", help="ignore an existing checkpoint; start empty")
    parser.add_argument(
        "--log-offset-s",
        type=float,
        default=0.0,
        metavar="S",
        help="seconds added to every odometry and IMU row's time to put it on the camera's clock "
        "(as opal run --log-offset-s; default 0)",
    )
    parser.add_argument(
        "--selftest",
        action="store_true",
        help="stream a clip through a real socket on loopback and compare with opal run",
    )
    parser.add_argument(
        "--clip", type=Path, help="for --selftest: the clip (default: a 12-frame synth clip with faults)"
    )
    parser.set_defaults(run=run)


def run(args: argparse.Namespace, config: Config) -> int:
    """Serve until SIGINT/SIGTERM, or run the self-test."""
    from opal.status import InputError

    if args.selftest:
        return _selftest(args, config)
    if args.calibration is None:
        raise InputError("--calibration", "opal serve needs the cameras' calibration.yaml")
    if not math.isfinite(args.log_offset_s):
        raise InputError("--log-offset-s", f"must be a finite number of seconds, got {args.log_offset_s}")
    from opal.app.serve import Service, listen, serve
    from opal.calibration import load_calibration

    calibration = load_calibration(args.calibration)
    try:
        service = Service(
            calibration, config, state_path=args.state, resume=not args.fresh, log_offset_s=args.log_offset_s
        )
    except ValueError as exc:
        raise InputError(args.state, str(exc).removeprefix(f"{args.state}: ")) from None
    host = args.host or config.serve.host
    port = config.serve.port if args.port is None else args.port
    try:
        listener = listen(host, port)
    except OSError as exc:
        raise InputError(f"{host}:{port}", f"cannot listen ({exc.strerror or exc})") from None
    stop = threading.Event()
    for number in (signal.SIGINT, signal.SIGTERM):
        signal.signal(number, lambda *_: stop.set())
    bound = listener.getsockname()
    resumed = f", resumed after {service.resumed_frames} frames" if service.resumed_frames else ""
    print(f"opal serve: listening on {bound[0]}:{bound[1]}{resumed}; memory -> {args.state}", flush=True)
    with listener:
        try:
            serve(service, listener, stop=stop)
        except (OSError, ValueError) as exc:  # the last save failed; the checkpoint before it is whole
            raise InputError(
                args.state, f"memory not saved at shutdown ({str(exc)[:200]}); the previous checkpoint is kept"
            ) from None
    print(f"opal serve: stopped after {service.frames} frames; memory saved to {args.state}")
    return 0


def _selftest(args: argparse.Namespace, config: Config) -> int:
    from opal.app.progress import progress_bar
    from opal.app.selftest import selftest

    what = args.clip or "a 12-frame synth clip with faults (rendered first)"
    print(f"opal serve --selftest: {what}: opal run, then the same frames through a socket on loopback")
    with tempfile.TemporaryDirectory(prefix="opal-selftest-") as tmp:
        bar, progress = progress_bar("selftest: streaming through the socket", False)
        with bar:
            problems = selftest(config, args.clip, workdir=Path(tmp), progress=progress)
    if problems:
        print("opal serve --selftest: FAILED, the served reports differ from opal run's:")
        for line in problems[:20]:
            print(f"  {line}")
        return 1
    print("opal serve --selftest: passed: every reply equals opal run's report for the same clip (timings aside)")
    return 0
