"""``opal config``: print the effective configuration."""

from __future__ import annotations

import argparse

import yaml

from opal.app.config import Config, dump_config

EXAMPLE = """\
example:
  opal config --set stereo.block_size=7 --set zones.stop_m=0.6
"""


def add_parser(sub: argparse._SubParsersAction, parents: list[argparse.ArgumentParser]) -> None:
    """Register the subcommand."""
    parser = sub.add_parser(
        "config",
        parents=parents,
        help="print the effective configuration as YAML",
        description="Print the configuration after --config and --set, as YAML; errors name the bad key and file.",
        epilog=EXAMPLE,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.set_defaults(run=run)


def run(args: argparse.Namespace, config: Config) -> int:
    """Print the config."""
    print(yaml.safe_dump(dump_config(config), sort_keys=False), end="")
    return 0
