"""callwm render"""

from __future__ import annotations

import argparse

from callwm.cli import config_arguments
from callwm.commands import config_from_args, not_implemented


def add_arguments(parser: argparse.ArgumentParser) -> None:
    config_arguments(parser)
    parser.add_argument("--map", help="road network (overrides sim.map)")
    parser.add_argument("--agents", type=int, help="number of agents (overrides sim.agents)")
    parser.add_argument("--steps", type=int, default=100, help="steps to render")
    parser.add_argument("--setting", help="information setting (overrides setting)")
    parser.add_argument("--out", required=True, help="output file: .gif or .mp4")


def run(args: argparse.Namespace) -> int:
    config_from_args(args)
    return not_implemented("render", "the BEV issue")
