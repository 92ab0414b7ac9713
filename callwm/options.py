"""The options every config-driven command takes, and the config they name.

Shared by ``callwm/commands/*`` and ``callwm/bench/*``, below ``callwm.cli`` (which loads
those modules): no command imports the CLI back.
"""

from __future__ import annotations

import argparse

from callwm.config import Config, load_config, preset_names
from callwm.errors import UserError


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


def parse_seeds(text: str) -> list[int]:
    """The comma-separated seeds of a ``--seeds`` option, each once."""
    parts = [p.strip() for p in text.split(",") if p.strip()]
    if not parts or not all(p.isdigit() for p in parts) or len(set(parts)) != len(parts):
        raise UserError(f"--seeds takes whole numbers, each once, e.g. --seeds 0,1,2; got '{text}'")
    return [int(p) for p in parts]
