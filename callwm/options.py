"""The options every config-driven command takes, and the config they name.

Shared by ``callwm/commands/*`` and ``callwm/bench/*``, below ``callwm.cli`` (which loads
those modules): no command imports the CLI back.
"""

from __future__ import annotations

import argparse

from callwm.config import Config, load_config, preset_names


def verbosity_arguments(parser: argparse.ArgumentParser, prefix: str) -> None:
    """-v / -q under ``<prefix>verbose`` and ``<prefix>quiet``: each level of subcommands
    has names of its own, which the defaults of the levels below it leave alone."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument(
        "-v", "--verbose", dest=f"{prefix}verbose", action="count", default=0, help="more output"
    )
    group.add_argument(
        "-q", "--quiet", dest=f"{prefix}quiet", action="store_true", help="warnings only"
    )


def config_arguments(parser: argparse.ArgumentParser) -> None:
    """The options every config-driven command takes."""
    group = parser.add_argument_group("configuration")
    group.add_argument(
        "--preset", default="quick", help=f"named preset ({', '.join(preset_names())})"
    )
    group.add_argument("--config", metavar="FILE", help="YAML file of config overrides")
    group.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override one config value, e.g. --set train.steps=1000 (repeatable)",
    )


def config_from_args(args: argparse.Namespace) -> Config:
    """The validated config named by ``--preset``, ``--config`` and ``--set``."""
    return load_config(args.preset, args.config, args.overrides)
