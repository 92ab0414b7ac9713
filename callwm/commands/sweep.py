"""callwm sweep"""

from __future__ import annotations

import argparse

from callwm.cli import config_arguments
from callwm.commands import config_from_args
from callwm.commands.compare import jobs_argument


def add_arguments(parser: argparse.ArgumentParser) -> None:
    config_arguments(parser)
    parser.add_argument("--param", required=True, help="config key to sweep, e.g. comm.c")
    parser.add_argument("--values", required=True, help="comma-separated values, e.g. 0,10,30")
    parser.add_argument("--out", metavar="DIR", help="output directory (default: new in runs/)")
    jobs_argument(parser)


def run(args: argparse.Namespace) -> int:
    from callwm.marl.compare import parse_values, sweep

    cfg = config_from_args(args)
    out = sweep(cfg, args.param, parse_values(args.values), args.out, jobs=args.jobs)
    print(f"report: {out / 'report.md'}")
    return 0
