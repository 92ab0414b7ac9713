"""callwm evaluate"""

from __future__ import annotations

import argparse

from callwm.commands import not_implemented


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dir", metavar="RUN_DIR", help="a run directory made by callwm train")
    parser.add_argument("--map", help="evaluate on another map (held-out generalisation)")


def run(args: argparse.Namespace) -> int:
    return not_implemented("evaluate", "the MARL training issue")
