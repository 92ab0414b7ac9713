"""callwm compare"""

from __future__ import annotations

import argparse

from callwm.config import SETTINGS
from callwm.options import config_arguments, config_from_args


def add_arguments(parser: argparse.ArgumentParser) -> None:
    config_arguments(parser)
    parser.add_argument("--out", metavar="DIR", help="output directory (default: new in runs/)")
    parser.add_argument(
        "--settings",
        default=",".join(SETTINGS),
        help=f"comma-separated information settings to run (default: {','.join(SETTINGS)})",
    )
    jobs_argument(parser)


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a whole number of at least 1, got '{text}'")
    return value


def jobs_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--jobs",
        type=_positive_int,
        metavar="N",
        help="runs trained at once, each in its own process (default: cores / model.threads "
        "when model.threads is set, else 1)",
    )


def run(args: argparse.Namespace) -> int:
    from callwm.errors import UserError
    from callwm.experiments.compare import compare

    settings = [s.strip() for s in args.settings.split(",") if s.strip()]
    bad = [s for s in settings if s not in SETTINGS]
    if bad or not settings:
        raise UserError(f"unknown setting(s) {bad}; choose from: {', '.join(SETTINGS)}")
    out = compare(config_from_args(args), args.out, settings, jobs=args.jobs)
    print(f"report: {out / 'report.md'}")
    return 0
