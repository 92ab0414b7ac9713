"""callwm bench TARGET: throughput benchmarks and a learning curve (learn).

Each target is a module ``callwm/bench/<target>.py`` with ``add_arguments(parser)`` and
``run(args) -> dict``; the dict is printed as one JSON object (``--json``) or a table.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import json

from callwm.errors import UserError
from callwm.options import verbosity_arguments

TARGETS: dict[str, str] = {
    "sim": "SUMO world stepping (env, agents, SUMO alone)",
    "bev": "BEV rasters and the env loop with BEV observations",
    "model": "DreamerV3 updates, transitions and policy steps; --params counts parameters",
    "comm": "message sizes and bandwidth per information setting",
    "train": "distributed rollout and training throughput by worker or learner count",
    "learn": "a learning curve: one run evaluated at fixed intervals (success, return, ...)",
    "information": "the value of information: a scripted driver in local, oracle and full",
}


def _module(target: str):
    name = f"callwm.bench.{target}"
    if importlib.util.find_spec(name) is None:
        return None
    return importlib.import_module(name)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="target", metavar="TARGET", required=True)
    for target, help_text in TARGETS.items():
        p = sub.add_parser(target, help=help_text, description=help_text)
        p.add_argument("--json", action="store_true", help="print one JSON object only")
        verbosity_arguments(p, "target_")  # -q / -v after the target's own arguments
        module = _module(target)
        if module is not None:
            module.add_arguments(p)


def run(args: argparse.Namespace) -> int:
    module = _module(args.target)
    if module is None:
        raise UserError(f"benchmark '{args.target}' is not implemented yet")
    result = module.run(args)
    if args.json:
        print(json.dumps(result, sort_keys=True))
    else:
        width = max(len(k) for k in result)
        for key, value in result.items():
            print(f"{key:<{width}}  {value}")
    return 0
