"""The ``opal`` command line: parse, load config, call one run function, set the exit code."""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence

from opal import __version__
from opal.app import commands
from opal.config_loader import ConfigError
from opal.status import InputError

DESCRIPTION = """\
OPAL: low-perspective stereo obstacle detection, tracking and mapping for a small lunar rover.

Every command has its own help: opal COMMAND --help.
"""


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser with every subcommand registered."""
    parser = argparse.ArgumentParser(
        prog="opal", description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--version", action="version", version=f"opal {__version__}")
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--config", metavar="FILE", help="YAML config (default: configs/default.yaml)")
    common.add_argument(
        "--set",
        metavar="SECTION.KEY=VALUE",
        action="append",
        default=[],
        dest="overrides",
        help="override one config value (repeatable)",
    )
    common.add_argument("-v", "--verbose", action="store_true", help="log progress details")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for command in commands.ALL:
        command.add_parser(sub, parents=[common])
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; return the process exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING, format="%(levelname)s %(name)s: %(message)s"
    )
    try:
        from opal.app.config import load_config

        config = load_config(args.config, args.overrides)
        return int(args.run(args, config))
    except (ConfigError, InputError) as exc:
        print(f"opal {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"opal {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
