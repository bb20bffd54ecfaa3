"""One module a subcommand, each with ``add_parser(subparsers, parents)`` setting ``run``."""

from opal.app.commands import (
    analyze_cmd,
    batch_cmd,
    calibrate_cmd,
    config_cmd,
    demo_cmd,
    export_cmd,
    inspect_cmd,
    label_cmd,
    reconstruct_cmd,
    run_cmd,
    serve_cmd,
    synth_cmd,
)

ALL = (
    demo_cmd,
    synth_cmd,
    run_cmd,
    reconstruct_cmd,
    analyze_cmd,
    batch_cmd,
    calibrate_cmd,
    label_cmd,
    serve_cmd,
    inspect_cmd,
    export_cmd,
    config_cmd,
)
