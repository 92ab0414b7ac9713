"""callwm bench information: what a task's information is worth, without learning.

The scripted driver (``callwm.marl.scripted``) follows its route and knows the other
vehicles only from its BEV's vehicle channels, so driving it in ``local`` (its own
sensor), ``oracle`` (LSI with perfect decoding: its neighbours within
``comm.range_max`` and what they see) and ``full`` (every vehicle in the BEV window)
measures the value of each setting's information on the task of a preset. For every
setting it drives ``--steps`` env steps on the held-out traffic of each seed of
``--seeds`` and reports success rate, collision rate and average return, each as a mean
with a 95 % interval over seeds and episodes (``callwm.report.intervals``), and each
setting's difference from ``local``, paired by seed.
"""

from __future__ import annotations

import argparse
import dataclasses
import shlex
import sys
import time
from typing import Any

from callwm.errors import UserError
from callwm.options import config_arguments, config_from_args, parse_seeds

METRICS = ("success_rate", "collision_rate", "avg_return")
DEFAULT_SETTINGS = "local,oracle,full"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    config_arguments(parser)
    parser.add_argument(
        "--settings",
        default=DEFAULT_SETTINGS,
        help=f"comma-separated information settings with BEVs from ground truth "
        f"(default {DEFAULT_SETTINGS})",
    )
    parser.add_argument(
        "--steps", type=int, default=3200, help="env steps per setting and seed (default 3200)"
    )
    parser.add_argument(
        "--seeds",
        help="comma-separated seeds whose evaluation traffic is driven (default: the config's seed)",
    )


def run(args: argparse.Namespace) -> dict[str, Any]:
    from callwm.marl.evaluate import EVAL_SEED_OFFSET
    from callwm.marl.scripted import drive
    from callwm.progress import progress_bar
    from callwm.report.intervals import episode_interval
    from callwm.settings import ground_truth_settings, setting_names

    if args.steps < 1:
        raise UserError(f"--steps takes env steps >= 1, got {args.steps}")
    cfg = config_from_args(args)
    settings = setting_names(args.settings)
    drawable = ground_truth_settings()
    for name in settings:
        if name not in drawable:
            raise UserError(
                f"setting '{name}' needs a trained world model; bench information drives "
                f"{', '.join(drawable)}"
            )
    seeds = [cfg.seed] if args.seeds is None else parse_seeds(args.seeds)
    records: dict[str, list[dict]] = {}
    table: dict[str, Any] = {}
    start = time.perf_counter()
    with progress_bar() as bar:
        for name in settings:
            run_cfg = dataclasses.replace(cfg, setting=name)
            recs, summaries = [], []
            for seed in seeds:
                rec = drive(run_cfg, args.steps, seed + EVAL_SEED_OFFSET, bar)
                recs.append(rec.episode_records())
                summaries.append(rec.summary())
            records[name] = recs
            table[name] = {
                **{k: episode_interval(recs, k).as_dict() for k in METRICS},
                "episodes": sum(s.episodes for s in summaries),
                "agent_steps": sum(s.agent_steps for s in summaries),
            }
    gains = {}
    if "local" in records:
        for name in settings:
            if name != "local":
                gains[f"{name}-local"] = {
                    k: _difference(records[name], records["local"], k) for k in METRICS
                }
    return {
        "command": shlex.join(["callwm", *sys.argv[1:]]),
        "preset": cfg.preset,
        "map": cfg.sim.map,
        "vehicles": cfg.sim.vehicles,
        "agents": cfg.sim.agents,
        "bev": dataclasses.asdict(cfg.bev),
        "listening_range_m": cfg.comm.range_max,
        "steps": args.steps,
        "seeds": seeds,
        "settings": table,
        "differences": gains,
        "wall_s": round(time.perf_counter() - start, 1),
    }


def _difference(a: list[dict], b: list[dict], key: str) -> dict[str, Any]:
    from callwm.report.intervals import episode_interval

    iv = episode_interval(a, key, minus=b)
    return {**iv.as_dict(), "excludes_zero": iv.excludes(0.0)}
