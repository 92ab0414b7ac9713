"""callwm bench train: experience collected and updates trained per second by Ray worker
count (``callwm.marl.distributed``).

Each count trains a fresh run of the preset (default ``smoke``) for ``--steps`` env steps
in a temporary directory; the figures are the driver loop's, from the run's summary, and
leave out Ray's and the workers' start-up. ``scaling`` divides each count's figures by the
first count's. With the train ratio fixed, updates follow the experience, so more workers
help only while the learner keeps up (``learner_busy`` < 1).
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
from pathlib import Path

from callwm.config import load_config
from callwm.errors import UserError
from callwm.layout import RunDir
from callwm.marl.distributed import train_on_ray
from callwm.marl.ray_session import ray_session


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--workers", default="1,2", help="worker counts, e.g. 1,2,4")
    parser.add_argument("--preset", default="smoke", help="named preset (default smoke)")
    parser.add_argument("--steps", type=int, default=240, help="env steps per count")
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override one config value (repeatable)",
    )
    parser.add_argument("--ray-address", metavar="ADDR", help="join this Ray cluster")


def _counts(text: str) -> list[int]:
    try:
        counts = [int(c) for c in text.split(",")]
    except ValueError:
        counts = []
    if not counts or min(counts) < 1:
        raise UserError(f"--workers takes worker counts >= 1 like 1,2,4, got '{text}'")
    return counts


def run(args: argparse.Namespace) -> dict:
    counts = _counts(args.workers)
    runs = []
    with tempfile.TemporaryDirectory() as tmp, ray_session(args.ray_address, max(counts)):
        for n in counts:
            overrides = [*args.overrides, f"train.workers={n}", f"train.steps={args.steps}"]
            cfg = load_config(args.preset, overrides=overrides)
            run_dir = train_on_ray(cfg, out=Path(tmp) / f"workers-{n}")
            s = json.loads(RunDir(run_dir).summary.read_text())
            update_ms = s["dist/update_ms"]  # None when the run did no update
            runs.append(
                {
                    "workers": n,
                    "env_steps_per_s": round(s["dist/env_steps_per_s"], 2),
                    "agent_transitions_per_s": round(s["dist/agent_steps_per_s"], 2),
                    "updates_per_s": round(s["dist/updates_per_s"], 3),
                    "updates": s["updates"],
                    "seconds": round(s["dist/seconds"], 2),
                    "worker_step_ms": round(s["dist/worker_step_ms"], 2),
                    "update_ms": None if update_ms is None else round(update_ms, 2),
                    "learner_busy": round(s["dist/learner_busy"], 3),
                }
            )
    base = runs[0]
    keys = ("env_steps_per_s", "updates_per_s")
    return {
        "preset": args.preset,
        "setting": cfg.setting,
        "agents": cfg.sim.agents,
        "steps": args.steps,
        "train_ratio": cfg.train.train_ratio,
        "cpus": os.cpu_count(),
        "runs": runs,
        "scaling": {
            str(r["workers"]): {k: round(r[k] / base[k], 3) if base[k] else None for k in keys}
            for r in runs[1:]
        },
    }
