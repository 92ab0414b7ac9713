"""How fast the world model learns to predict the reward on the empty road (WM updates only).

    python -m scripts.measure.reward_learning UPDATES [--set KEY=VALUE ...]

Collects random-policy transitions on an empty straight road whose agents join standing
still (``--train-steps``, 1,500 env steps, to train on; ``--test-steps``, 400, on another
seed to test on), trains a fresh world
model on them for UPDATES world-model-only updates (batch 4 x 16 unless told), and prints the
correlation and the mean squared error of the predicted reward against the true reward of
the test transitions after 50, 100, 200, 400, 800 and 1,200 updates. A model that has
learned what the reward depends on reaches a correlation near 1.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch

from callwm.config import load_config
from callwm.dreamer.replay import Replay
from callwm.marl.runtime import build_runtime, make_trainer

EMPTY_ROAD_FROM_STANDSTILL = [
    "setting=local",
    "sim.vehicles=0",
    "sim.agent_speed=0",
    "sim.lane_changes=0",
    "model.wm_lr=3e-4",
    "model.threads=1",
    "bev.size=32",
    "bev.meters=16",
    "bev.ego_offset=6",
]
CHECKPOINTS = (50, 100, 200, 400, 800, 1200)


def collect(cfg, seed: int, steps: int) -> Replay:
    rt = build_runtime(cfg, seed=seed)
    replay = Replay(cfg.sim.agents, 100_000, rt.rollout.obs.shape[1:])
    rt.rollout.on_step(lambda batch: batch.add_to(replay))
    try:
        for _ in range(steps):
            rt.rollout.step(explore=True, random=True)
    finally:
        rt.close()
    return replay


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("updates", type=int)
    parser.add_argument("--batch", type=int, default=4, help="sequences per update")
    parser.add_argument("--length", type=int, default=16, help="steps per sequence")
    parser.add_argument("--train-steps", type=int, default=1500, help="env steps to train on")
    parser.add_argument("--test-steps", type=int, default=400, help="env steps to test on")
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    args = parser.parse_args()
    cfg = load_config("smoke", overrides=[*EMPTY_ROAD_FROM_STANDSTILL, *args.overrides])
    train, test = collect(cfg, 0, args.train_steps), collect(cfg, 1, args.test_steps)
    trainer = make_trainer(cfg, seed=0)
    rng = np.random.default_rng(0)
    held_out = trainer.to_tensors(test.sample(16, 16, np.random.default_rng(5)))
    rows = []
    for update in range(1, args.updates + 1):
        trainer.update(train.sample(args.batch, args.length, rng), behavior=False)
        if update in CHECKPOINTS:
            with torch.no_grad():
                _, post, _ = trainer.wm.loss(held_out, trainer.generator)
                pred = trainer.wm.twohot.mean(trainer.wm.reward(post.feat())).flatten()
            true = held_out["reward"].float().flatten()
            corr = float(np.corrcoef(pred.numpy(), true.numpy())[0, 1])
            mse = float(((pred - true) ** 2).mean())
            rows.append({"updates": update, "reward_corr": corr, "reward_mse": mse})
            print(json.dumps(rows[-1]), flush=True)
    print(json.dumps({"overrides": args.overrides, "reward_var": float(true.var()), "rows": rows}))


if __name__ == "__main__":
    main()
