"""callwm sweep"""

from __future__ import annotations

import argparse

from callwm.commands.compare import jobs_argument
from callwm.layout import ExperimentDir
from callwm.options import config_arguments, config_from_args


def add_arguments(parser: argparse.ArgumentParser) -> None:
    config_arguments(parser)
    parser.add_argument("--param", required=True, help="config key to sweep, e.g. comm.c")
    parser.add_argument(
        "--values",
        help="comma-separated values, e.g. 0,1,2; comm.c without it: values from always "
        "widening to never widening, in the unit of comm.error",
    )
    parser.add_argument("--out", metavar="DIR", help="output directory (default: new in runs/)")
    jobs_argument(parser)


def run(args: argparse.Namespace) -> int:
    from callwm.experiments.sweep import parse_values, sweep

    cfg = config_from_args(args)
    values = parse_values(args.values) if args.values is not None else None
    out = sweep(cfg, args.param, values, args.out, jobs=args.jobs)
    print(f"report: {ExperimentDir(out).report}")
    return 0
