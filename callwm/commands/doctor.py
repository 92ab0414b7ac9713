"""callwm doctor"""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--run-root", default="runs", help="directory runs are written under")


def run(args: argparse.Namespace) -> int:
    from callwm.doctor import doctor

    return doctor(args.run_root)
