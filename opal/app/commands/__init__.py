"""One module a subcommand, each with ``add_parser(subparsers, parents)`` setting ``run``."""

from opal.app.commands import config_cmd, inspect_cmd

ALL = (config_cmd, inspect_cmd)
