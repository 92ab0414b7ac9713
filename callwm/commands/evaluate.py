"""callwm evaluate"""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dir", metavar="RUN_DIR", help="a run directory made by callwm train")
    parser.add_argument(
        "--map",
        help="evaluate on another map (a name from callwm maps list, or an .xodr file: held-out roads)",
    )


def run(args: argparse.Namespace) -> int:
    from callwm.layout import EvalDir
    from callwm.marl.evaluate import evaluate

    print(EvalDir(evaluate(args.run_dir, args.map)).metrics_table.read_text())
    return 0
