"""One module per ``callwm`` subcommand: ``add_arguments(parser)`` and ``run(args)``."""

from __future__ import annotations

import argparse

from callwm.config import Config, load_config
from callwm.errors import UserError


def config_from_args(args: argparse.Namespace) -> Config:
    """The validated config named by ``--preset``, ``--config`` and ``--set``."""
    return load_config(args.preset, args.config, args.overrides)


def not_implemented(command: str, issue: str) -> int:
    """What a subcommand says until the issue that builds it lands."""
    raise UserError(f"'{command}' is not implemented yet ({issue})")
