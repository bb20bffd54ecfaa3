"""One module a subcommand, each with ``add_parser(subparsers, parents)`` setting ``run``."""

from opal.app.commands import config_cmd, inspect_cmd, synth_cmd

ALL = (synth_cmd, inspect_cmd, config_cmd)
