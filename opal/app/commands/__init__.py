"""One module a subcommand, each with ``add_parser(subparsers, parents)`` setting ``run``."""

from opal.app.commands import calibrate_cmd, config_cmd, inspect_cmd, synth_cmd

ALL = (synth_cmd, calibrate_cmd, inspect_cmd, config_cmd)
