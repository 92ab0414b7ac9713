"""callwm compare"""

from __future__ import annotations

import argparse

from callwm.cli import config_arguments
from callwm.commands import config_from_args
from callwm.config import SETTINGS


def add_arguments(parser: argparse.ArgumentParser) -> None:
    config_arguments(parser)
    parser.add_argument("--out", metavar="DIR", help="output directory (default: new in runs/)")
    parser.add_argument(
        "--settings",
        default=",".join(SETTINGS),
        help=f"comma-separated information settings to run (default: {','.join(SETTINGS)})",
    )


def run(args: argparse.Namespace) -> int:
    from callwm.errors import UserError
    from callwm.marl.compare import compare

    settings = [s.strip() for s in args.settings.split(",") if s.strip()]
    bad = [s for s in settings if s not in SETTINGS]
    if bad or not settings:
        raise UserError(f"unknown setting(s) {bad}; choose from: {', '.join(SETTINGS)}")
    out = compare(config_from_args(args), args.out, settings)
    print(f"report: {out / 'report.md'}")
    return 0
