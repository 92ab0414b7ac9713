"""callwm bench model: DreamerV3 update and policy-step throughput, parameter counts.

The batch is random 0/255 masks of the BEV's shape: the cost of an update does not
depend on the pixel values. Each phase of an update (``callwm.dreamer.phases``) gets its
time, its FLOPs (counted by torch's FLOP counter, matmuls and convolutions) and the
GFLOP/s it reaches, against this machine's peak: a timed square matmul in the update's
precision on the same threads. ``--clock cpu`` reads every time from this process's CPU
time instead of the elapsed time: on a CPU that other jobs share, with one torch thread,
that is what an update costs rather than the share of the core it got.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np
import torch

from callwm.bev.frame import CHANNELS as BEV_CHANNELS
from callwm.config import ModelConfig
from callwm.dreamer import phases
from callwm.dreamer.sizes import SIZES
from callwm.dreamer.trainer import Trainer
from callwm.errors import UserError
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
    parser.add_argument(
        "--clock",
        choices=list(CLOCKS),
        default="wall",
        help="wall: elapsed seconds; cpu: this process's CPU seconds (a CPU run on a "
        "machine other jobs share)",
    )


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


PEAK_SIDE = 1024  # the square matmul that measures the peak
# what the times are read from: elapsed time, or the CPU time of this process (with one
# torch thread, what an update costs on a core that other jobs share)
CLOCKS = {"wall": time.perf_counter, "cpu": time.process_time}


def peak_gflops(
    precision: str, device: torch.device, reps: int = 5, clock: Callable[[], float] | None = None
) -> float:
    """GFLOP/s of a PEAK_SIDE^3 matmul in ``precision`` (best of ``reps``)."""
    clock = clock or time.perf_counter
    dtype = torch.bfloat16 if precision == "bf16" else torch.float32
    gen = torch.Generator(device).manual_seed(0)
    a, b = (torch.randn(PEAK_SIDE, PEAK_SIDE, generator=gen, device=device) for _ in "ab")
    a, b = a.to(dtype), b.to(dtype)
    best = float("inf")
    for _ in range(reps + 1):  # the first is a warm-up
        phases.synchronize(device)
        t0 = clock()
        a @ b
        phases.synchronize(device)
        best = min(best, clock() - t0)
    return 2 * PEAK_SIDE**3 / best / 1e9


def phase_table(
    trainer: Trainer, batch: dict, updates: int, clock: Callable[[], float] | None = None
) -> dict[str, dict]:
    """Seconds per update, share, GFLOP and GFLOP/s of each phase of an update."""
    with phases.record(trainer.device, flops=True) as counted:  # one update, FLOPs only
        trainer.update(batch)
    with phases.record(trainer.device, clock=clock) as timed:
        for _ in range(updates):
            trainer.update(batch)
    total = sum(timed.seconds.values())
    table = {}
    for name in phases.PHASES:
        seconds = timed.seconds.get(name, 0.0) / updates
        gflop = counted.flop.get(name, 0) / 1e9
        table[name] = {
            "s": round(seconds, 5),
            "share": round(seconds * updates / total, 4) if total else 0.0,
            "gflop": round(gflop, 4),
            "gflops": round(gflop / seconds, 2) if seconds else 0.0,
        }
    return table


def run(args: argparse.Namespace) -> dict:
    cfg = ModelConfig(
        size=args.size, image=args.image, threads=args.threads, precision=args.precision
    )
    trainer = Trainer(cfg, channels=CHANNELS, actions=ACTIONS)
    if args.clock == "cpu" and trainer.device.type != "cpu":
        raise UserError("--clock cpu times CPU runs; on a GPU use --clock wall")
    clock = CLOCKS[args.clock]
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
    t0 = clock()
    for _ in range(args.updates):
        trainer.update(batch)
    per_update = (clock() - t0) / args.updates
    table = phase_table(trainer, batch, args.updates, clock)
    gflop = sum(p["gflop"] for p in table.values())
    peak = peak_gflops(trainer.precision, trainer.device, clock=clock)

    step = _batch(rng, args.agents, 1, args.image)
    obs, prev, first = step["image"][:, 0], step["action"][:, 0], step["is_first"][:, 0]
    _, state = trainer.policy_step(obs, None, prev, first)
    reps = 20
    t0 = clock()
    for _ in range(reps):
        _, state = trainer.policy_step(obs, state, prev, first)
    policy_ms = (clock() - t0) / reps * 1000
    out.update(
        {
            "batch": args.batch,
            "length": args.length,
            "precision": trainer.precision,
            "threads": torch.get_num_threads(),
            "clock": args.clock,
            "s_per_update": round(per_update, 4),
            "updates_per_s": round(1.0 / per_update, 4),
            "transitions_per_s": round(args.batch * args.length / per_update, 1),
            "policy_step_ms": round(policy_ms, 3),
            "policy_agents": args.agents,
            "gflop_per_update": round(gflop, 3),
            "gflops": round(gflop / per_update, 2),
            "peak_gflops": round(peak, 2),
            "peak_share": round(gflop / per_update / peak, 4),
            "phases": table,
        }
    )
    return out
