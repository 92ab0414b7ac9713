"""callwm train"""

from __future__ import annotations

import argparse

from callwm.options import config_arguments, config_from_args


def add_arguments(parser: argparse.ArgumentParser) -> None:
    config_arguments(parser)
    parser.add_argument("--out", metavar="DIR", help="run directory (default: a new one in runs/)")
    parser.add_argument("--resume", metavar="RUN_DIR", help="resume a run from its last checkpoint")
    parser.add_argument(
        "--workers",
        type=int,
        metavar="N",
        help="collect experience on N Ray rollout workers (train.workers; 0: in-process)",
    )
    parser.add_argument(
        "--learners",
        type=int,
        metavar="N",
        help="update data-parallel in N learner processes (train.learners; default 1)",
    )
    parser.add_argument(
        "--ray-address",
        metavar="ADDR",
        help="join this Ray cluster (e.g. ray://head:10001); default: start a local Ray",
    )


def run(args: argparse.Namespace) -> int:
    import json

    from rich.console import Console
    from rich.table import Table

    from callwm.errors import UserError
    from callwm.layout import RunDir
    from callwm.marl.train import summary_rows, train

    if args.resume:
        if args.overrides or args.config or args.out or args.workers is not None:
            raise UserError(
                "--resume continues with the run's saved config (workers included) and "
                "directory; drop --set, --config, --out and --workers"
            )
        run_dir = train(
            None, resume=args.resume, ray_address=args.ray_address, learners=args.learners
        )
    else:
        for key in ("workers", "learners"):
            if getattr(args, key) is not None:
                args.overrides.append(f"train.{key}={getattr(args, key)}")
        run_dir = train(config_from_args(args), out=args.out, ray_address=args.ray_address)
    if run_dir is None:  # a rank other than 0 under torchrun
        return 0
    summary = json.loads(RunDir(run_dir).summary.read_text())
    table = Table(title=f"callwm train: {run_dir}")
    table.add_column("metric")
    table.add_column("value", justify="right")
    for name, value in summary_rows(summary):
        table.add_row(name, value)
    Console().print(table)
    return 0
