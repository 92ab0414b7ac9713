"""callwm frontier"""

from __future__ import annotations

import argparse

from callwm.commands.compare import jobs_argument
from callwm.layout import ExperimentDir
from callwm.options import config_arguments, config_from_args


def add_arguments(parser: argparse.ArgumentParser) -> None:
    config_arguments(parser)
    parser.add_argument("--out", metavar="DIR", help="output directory (default: new in runs/)")
    parser.add_argument(
        "--seeds",
        metavar="N,N",
        help="comma-separated seeds every point trains with (default: the config's seeds, "
        "made up to three)",
    )
    parser.add_argument(
        "--ranges",
        metavar="M,M",
        help="comma-separated fixed ranges in metres, 0 for the local setting "
        "(default: 0,5,10,20,40,60)",
    )
    parser.add_argument(
        "--c",
        metavar="C,C",
        help="comma-separated thresholds of call, in the unit of comm.error (default: "
        "three across that unit, the config's c among them)",
    )
    parser.add_argument(
        "--mode",
        choices=("world_model", "full"),
        default="world_model",
        help="train.mode of every run: world_model (default: the world model alone learns, "
        "on the keep-lane drive; no success axis) or full (the policy learns too)",
    )
    parser.add_argument(
        "--json", action="store_true", help="print frontier.json (every point, the finding)"
    )
    jobs_argument(parser)


def run(args: argparse.Namespace) -> int:
    from callwm.config import with_overrides
    from callwm.experiments.frontier import default_seeds, frontier, parse_numbers
    from callwm.options import parse_seeds

    cfg = config_from_args(args)
    seeds = default_seeds(cfg) if args.seeds is None else parse_seeds(args.seeds)
    cfg = with_overrides(cfg, [f"seeds=[{','.join(map(str, seeds))}]"])
    ranges = None if args.ranges is None else parse_numbers(args.ranges, "--ranges")
    cs = None if args.c is None else parse_numbers(args.c, "--c")
    experiment = ExperimentDir(frontier(cfg, args.out, ranges, cs, mode=args.mode, jobs=args.jobs))
    if args.json:
        print(experiment.frontier_table.read_text())
    else:
        print(f"report: {experiment.report}")
    return 0
