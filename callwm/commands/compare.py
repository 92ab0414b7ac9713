"""callwm compare"""

from __future__ import annotations

import argparse

from callwm.layout import ExperimentDir
from callwm.options import config_arguments, config_from_args
from callwm.settings import SETTINGS, compared_settings, setting_named, setting_names


def add_arguments(parser: argparse.ArgumentParser) -> None:
    config_arguments(parser)
    parser.add_argument("--out", metavar="DIR", help="output directory (default: new in runs/)")
    parser.add_argument(
        "--settings",
        default=",".join(compared_settings()),
        help=f"comma-separated information settings to run, of {', '.join(SETTINGS)} "
        f"(default: {','.join(compared_settings())})",
    )
    parser.add_argument(
        "--vehicles",
        type=_counts,
        metavar="N,N",
        help="the scale experiment: train and evaluate every setting at each of these "
        "background-vehicle counts (e.g. 150,250); the report adds a scale table",
    )
    jobs_argument(parser)


def _counts(text: str) -> list[int]:
    parts = [p.strip() for p in text.split(",")]
    if not all(p.isdigit() for p in parts):
        raise argparse.ArgumentTypeError(
            f"give whole numbers of vehicles separated by commas, e.g. 150,250; got '{text}'"
        )
    counts = [int(p) for p in parts]
    if len(set(counts)) != len(counts):
        raise argparse.ArgumentTypeError(f"give each vehicle count once, got '{text}'")
    return counts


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
    from callwm.experiments.compare import compare

    settings = setting_names(args.settings)
    # the config is checked as one of its runs: one that can hold model.groups if any can
    # (compare runs lsi and lss without them)
    base = next((s for s in settings if not setting_named(s).one_model), settings[0])
    args.overrides = [*args.overrides, f"setting={base}"]
    out = compare(
        config_from_args(args), args.out, settings, jobs=args.jobs, vehicles=args.vehicles
    )
    print(f"report: {ExperimentDir(out).report}")
    return 0
