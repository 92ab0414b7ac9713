"""callwm train"""

from __future__ import annotations

import argparse

from callwm.cli import config_arguments
from callwm.commands import config_from_args


def add_arguments(parser: argparse.ArgumentParser) -> None:
    config_arguments(parser)
    parser.add_argument("--out", metavar="DIR", help="run directory (default: a new one in runs/)")
    parser.add_argument("--resume", metavar="RUN_DIR", help="resume a run from its last checkpoint")


def run(args: argparse.Namespace) -> int:
    import json

    from rich.console import Console
    from rich.table import Table

    from callwm.errors import UserError
    from callwm.marl.train import summary_rows, train

    if args.resume:
        if args.overrides or args.config or args.out:
            raise UserError(
                "--resume continues with the run's saved config and directory; "
                "drop --set, --config and --out"
            )
        run_dir = train(None, resume=args.resume)
    else:
        run_dir = train(config_from_args(args), out=args.out)
    summary = json.loads((run_dir / "train_summary.json").read_text())
    table = Table(title=f"callwm train: {run_dir}")
    table.add_column("metric")
    table.add_column("value", justify="right")
    for name, value in summary_rows(summary):
        table.add_row(name, value)
    Console().print(table)
    return 0
