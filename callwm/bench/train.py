"""callwm bench train: experience collected and updates trained per second by Ray worker
count (``callwm.marl.distributed``), or (``--learners``) updates per second by learner
count (``callwm.marl.learners``).

``--group-actors``: a hetero run of two model groups (the agents' halves, unless
``model.groups`` is set) trained for ``--steps`` env steps with the groups learning in
the run's process, then with one Ray actor each (``callwm.marl.group_actors``);
``speedup`` is the first's wall time over the second's.

``--learners``: for each count N, N processes started by torchrun's elastic agent
update the preset's model data-parallel on batches of ``train.batch`` sequences from a
replay filled by ``--fill`` random-driving steps of the preset's world, as a run's rank 0
samples and shares them out; ``--rounds`` rounds of ``--updates`` of them are timed on
rank 0 after two untimed ones, and the best round counts (N = 1: one process, no group). ``transitions_per_s`` counts the replayed
transitions (batch x length per update).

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
import time
from pathlib import Path

from callwm.config import load_config
from callwm.errors import UserError
from callwm.layout import RunDir
from callwm.marl.distributed import train_on_ray
from callwm.marl.learners import on_torchrun
from callwm.marl.ray_session import ray_session
from callwm.marl.train import train


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--workers", default="1,2", help="worker counts, e.g. 1,2,4")
    parser.add_argument(
        "--learners", metavar="COUNTS", help="learner counts instead, e.g. 1,2 (preset quick)"
    )
    parser.add_argument("--updates", type=int, default=40, help="timed updates per learner count")
    parser.add_argument("--fill", type=int, default=200, help="env steps that fill the replay")
    parser.add_argument(
        "--rounds", type=int, default=3, help="timed rounds of --updates per count; the best"
    )
    parser.add_argument(
        "--group-actors",
        action="store_true",
        help="two model groups trained in process, then with one Ray actor each "
        "(train.group_actors; preset quick, setting hetero)",
    )
    parser.add_argument(
        "--preset", help="named preset (default smoke; with --learners or --group-actors, quick)"
    )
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


def _counts(text: str, flag: str = "--workers") -> list[int]:
    try:
        counts = [int(c) for c in text.split(",")]
    except ValueError:
        counts = []
    if not counts or min(counts) < 1:
        raise UserError(f"{flag} takes counts >= 1 like 1,2,4, got '{text}'")
    return counts


def run(args: argparse.Namespace) -> dict:
    if args.learners is not None and args.group_actors:
        raise UserError("--learners and --group-actors time different things: give one")
    if args.learners is not None:
        return _learners(args)
    if args.group_actors:
        return _group_actors(args)
    counts = _counts(args.workers)
    runs = []
    with tempfile.TemporaryDirectory() as tmp, ray_session(args.ray_address, max(counts)):
        for n in counts:
            overrides = [*args.overrides, f"train.workers={n}", f"train.steps={args.steps}"]
            cfg = load_config(args.preset or "smoke", overrides=overrides)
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
        "preset": cfg.preset,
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


def _learners(args: argparse.Namespace) -> dict:
    counts = _counts(args.learners, "--learners")
    if min(args.updates, args.fill, args.rounds) < 1:
        raise UserError("--updates, --fill and --rounds take counts >= 1")
    preset = args.preset or "quick"
    base = load_config(preset, overrides=args.overrides)
    runs = []
    for n in counts:
        cfg = load_config(preset, overrides=[*args.overrides, f"train.learners={n}"])
        job = {"cfg": cfg, "updates": args.updates, "fill": args.fill, "rounds": args.rounds}
        seconds = _timed_updates(job) if n == 1 else on_torchrun(n, _timed_updates, job)[0]
        ups = args.updates / seconds
        runs.append(
            {
                "learners": n,
                "updates_per_s": round(ups, 3),
                "transitions_per_s": round(ups * cfg.train.batch * cfg.train.length, 1),
                "update_ms": round(1000 / ups, 1),
                "seconds": round(seconds, 2),
            }
        )
    keys = ("updates_per_s",)
    return {
        "preset": preset,
        "size": base.model.size,
        "image": base.model.image,
        "batch": base.train.batch,
        "length": base.train.length,
        "precision": base.model.precision,
        "threads_per_learner": base.model.threads,
        "updates": args.updates,
        "rounds": args.rounds,
        "cpus": os.cpu_count(),
        "runs": runs,
        "scaling": {
            str(r["learners"]): {k: round(r[k] / runs[0][k], 3) for k in keys} for r in runs[1:]
        },
    }


def _group_actors(args: argparse.Namespace) -> dict:
    """A fresh run of ``--steps`` env steps with the groups learning in the run's process,
    then with ``train.group_actors``; wall time from start to end (SUMO's and, with
    actors, Ray's start-up in it)."""
    preset = args.preset or "quick"
    overrides = ["setting=hetero", *args.overrides, f"train.steps={args.steps}"]
    cfg = load_config(preset, overrides=overrides)
    if not cfg.model.groups:  # two groups of the agents, halves
        half = cfg.sim.agents // 2
        if half < 1:
            raise UserError("--group-actors needs at least 2 agents: set sim.agents")
        groups = f"model.groups=[{{agents: {half}}}, {{agents: {cfg.sim.agents - half}}}]"
        overrides.append(groups)
    if args.steps <= cfg.train.prefill:
        raise UserError(
            f"--steps {args.steps} ends within the prefill of {cfg.train.prefill} steps, so "
            "there is no update to time: give more --steps or --set train.prefill=N"
        )
    runs = []
    with tempfile.TemporaryDirectory() as tmp, ray_session(args.ray_address, 2):
        for actors in (False, True):
            cfg = load_config(preset, overrides=[*overrides, f"train.group_actors={actors}"])
            t0 = time.perf_counter()
            run_dir = train(cfg, out=Path(tmp) / f"actors-{actors}", ray_address=args.ray_address)
            seconds = time.perf_counter() - t0
            s = json.loads(RunDir(run_dir).summary.read_text())
            runs.append(
                {
                    "group_actors": actors,
                    "seconds": round(seconds, 2),
                    "env_steps_per_s": round(s["steps"] / seconds, 3),
                    "updates": s["updates"],
                    "updates_per_s": round(s["updates"] / seconds, 3),
                }
            )
    return {
        "preset": preset,
        "setting": cfg.setting,
        "groups": [
            {"agents": g.agents, "size": g.size or cfg.model.size} for g in cfg.model.groups
        ],
        "threads_per_group": cfg.model.threads,
        "steps": args.steps,
        "prefill": cfg.train.prefill,
        "pretrain": cfg.train.pretrain,
        "train_ratio": cfg.train.train_ratio,
        "cpus": os.cpu_count(),
        "runs": runs,
        "speedup": round(runs[0]["seconds"] / runs[1]["seconds"], 3),
    }


def _timed_updates(job: dict) -> float:
    """One rank of ``_learners``: rank 0 fills a replay, shares out batches and times the
    updates; the others follow. Returns rank 0's best round in seconds (None elsewhere)."""
    import numpy as np
    import torch.distributed as dist

    from callwm.bev.frame import CHANNELS
    from callwm.dreamer.replay import Replay
    from callwm.marl.learners import Ranks, follow, join_group
    from callwm.marl.runtime import build_runtime, make_trainers

    cfg, n = job["cfg"], job["cfg"].train.learners
    if n > 1:
        cfg = join_group(cfg)
        if dist.get_rank() > 0:
            follow(make_trainers(cfg, cfg.seed)[0])  # one group: several refuse learners
            return None
    t = cfg.train
    rt = build_runtime(cfg, seed=cfg.seed)
    shape = (len(CHANNELS), cfg.model.image, cfg.model.image)
    replay = Replay(cfg.sim.agents, t.replay_capacity, shape)
    rt.rollout.on_step(lambda batch: batch.add_to(replay))
    for _ in range(job["fill"]):
        rt.rollout.step(explore=True, random=True)
    rt.close()
    rng = np.random.default_rng(cfg.seed)
    ranks = Ranks() if n > 1 else None

    def update() -> None:
        batch = replay.sample(t.batch, t.length, rng)
        if ranks is None:
            rt.trainer.update(batch)
        else:
            ranks.update(rt.trainer, batch, True)

    for _ in range(2):  # warm-up: allocations and the first sync
        update()
    rounds = []
    for _ in range(job["rounds"]):
        t0 = time.perf_counter()
        for _ in range(job["updates"]):
            update()
        rounds.append(time.perf_counter() - t0)
    seconds = min(rounds)
    if ranks is not None:
        ranks.stop()
    return seconds
