"""One module a subcommand, each with ``add_parser(subparsers, parents)`` setting ``run``."""

from opal.app.commands import calibrate_cmd, config_cmd, inspect_cmd, run_cmd, synth_cmd

ALL = (synth_cmd, run_cmd, calibrate_cmd, inspect_cmd, config_cmd)
