"""callwm bench model: DreamerV3 update and policy-step throughput, parameter counts.

The batch is random 0/255 masks of the BEV's shape: the cost of an update does not
depend on the pixel values.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from callwm.bev.frame import CHANNELS as BEV_CHANNELS
from callwm.config import ModelConfig
from callwm.dreamer.sizes import SIZES
from callwm.dreamer.trainer import Trainer
from callwm.sim.dynamics import ACTIONS as ACTION_TABLE

ACTIONS = len(ACTION_TABLE)  # the paper's discrete action table
CHANNELS = len(BEV_CHANNELS)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--size", choices=list(SIZES), default="S")
    parser.add_argument("--image", type=int, default=64, help="model input pixels per side")
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--length", type=int, default=64)
    parser.add_argument("--agents", type=int, default=10, help="agents in one policy step")
    parser.add_argument("--updates", type=int, default=3, help="timed updates (after 1 warm-up)")
    parser.add_argument("--precision", choices=["auto", "fp32", "bf16"], default="auto")
    parser.add_argument("--threads", type=int, default=0, help="torch threads (0: default)")
    parser.add_argument("--params", action="store_true", help="only count parameters")


def _count(module: torch.nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def _batch(rng: np.random.Generator, b: int, t: int, image: int) -> dict[str, np.ndarray]:
    return {
        "image": (rng.random((b, t, CHANNELS, image, image)) < 0.2).astype(np.uint8) * 255,
        "action": rng.integers(0, ACTIONS, (b, t)),
        "reward": rng.normal(size=(b, t)).astype(np.float32),
        "is_first": rng.random((b, t)) < 0.01,
        "is_terminal": rng.random((b, t)) < 0.01,
    }


def run(args: argparse.Namespace) -> dict:
    cfg = ModelConfig(
        size=args.size, image=args.image, threads=args.threads, precision=args.precision
    )
    trainer = Trainer(cfg, channels=CHANNELS, actions=ACTIONS)
    wm, beh = trainer.wm, trainer.behavior
    out = {
        "size": args.size,
        "image": args.image,
        "params_total": _count(wm) + _count(beh.actor) + _count(beh.critic),
        "params_world_model": _count(wm),
        "params_actor": _count(beh.actor),
        "params_critic": _count(beh.critic),
        **{f"params_{k}": _count(getattr(wm, k)) for k in ("encoder", "rssm", "decoder")},
    }
    if args.params:
        return out
    rng = np.random.default_rng(0)
    batch = _batch(rng, args.batch, args.length, args.image)
    trainer.update(batch)  # warm-up: allocator, kernels
    t0 = time.perf_counter()
    for _ in range(args.updates):
        trainer.update(batch)
    per_update = (time.perf_counter() - t0) / args.updates

    step = _batch(rng, args.agents, 1, args.image)
    obs, prev, first = step["image"][:, 0], step["action"][:, 0], step["is_first"][:, 0]
    _, state = trainer.policy_step(obs, None, prev, first)
    reps = 20
    t0 = time.perf_counter()
    for _ in range(reps):
        _, state = trainer.policy_step(obs, state, prev, first)
    policy_ms = (time.perf_counter() - t0) / reps * 1000
    out.update(
        {
            "batch": args.batch,
            "length": args.length,
            "precision": trainer.precision,
            "threads": torch.get_num_threads(),
            "s_per_update": round(per_update, 4),
            "updates_per_s": round(1.0 / per_update, 4),
            "transitions_per_s": round(args.batch * args.length / per_update, 1),
            "policy_step_ms": round(policy_ms, 3),
            "policy_agents": args.agents,
        }
    )
    return out
