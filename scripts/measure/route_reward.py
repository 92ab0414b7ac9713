"""Does a trained run's world model see where its route lies? Reward and route, by distance.

    python -m scripts.measure.route_reward RUN_DIR [--steps 400]

Drives the run's policy mode on the evaluation traffic seed, as ``callwm evaluate`` does,
and pairs every agent step's posterior state with what the env paid for it. Prints JSON,
per bin of the agent's distance from its route's centre line (on it, beside it, one lane
over and more): the steps in the bin, the reward the world model's reward head predicts
from the posterior, the true reward and its route (``target``) term, and the IoU of the
``ego_route`` channel decoded from the posterior against the frame's own. A world model
that sees its route predicts a lower reward one lane over than on the route, as the env
pays it.
"""

from __future__ import annotations

import argparse
import json
import pathlib

import numpy as np
import torch

from callwm.bev.frame import CHANNEL_INDEX
from callwm.layout import RunDir
from callwm.marl.evaluate import evaluation_runtime
from callwm.sim.env import agent_name

BINS = ((0.0, 0.5), (0.5, 1.5), (1.5, 2.5), (2.5, 5.0), (5.0, np.inf))  # m from the route
ROUTE = CHANNEL_INDEX["ego_route"]


def route_distances(fleet) -> dict[str, float]:
    """Agent name -> its centre's distance from the nearest point of its route."""
    d2 = (fleet.path_x - fleet.x[:, None]) ** 2 + (fleet.path_y - fleet.y[:, None]) ** 2
    dist = np.sqrt(d2.min(axis=1))
    return {agent_name(v): float(d) for v, d in zip(fleet.ids, dist, strict=True)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=pathlib.Path)
    parser.add_argument("--steps", type=int, default=400)
    args = parser.parse_args()
    cfg, rt = evaluation_runtime(args.run)
    trainer = rt.trainer
    rollout, wm, env_step = rt.rollout, trainer.wm, rt.env.step
    paid: dict[int, tuple[float, float, float]] = {}  # slot -> reward, distance, target term

    def step(actions):
        out = env_step(actions)
        dist = route_distances(rt.env.world.fleet)
        for name, reward in out[1].items():
            if name in rollout.slots.of and name in dist:
                target = out[4][name]["reward_terms"]["target"]
                paid[rollout.slots.of[name]] = (reward, dist[name], target)
        return out

    rt.env.step = step
    rows = []  # predicted reward, reward, distance, target term, route IoU
    for _ in range(args.steps):
        before = dict(paid)
        paid.clear()
        rollout.step(explore=False)  # its posterior is that of the frames ``before`` paid for
        with torch.no_grad():
            state = rollout.groups[0].state  # one group: the runs measured have one model
            predicted = wm.twohot.mean(wm.reward(state.feat())).cpu().numpy()
            decoded = (wm.decode(state.z, state.h)[:, ROUTE] > 0).cpu().numpy()
        route = rollout.obs[:, ROUTE] > 127
        iou = (decoded & route).sum((1, 2)) / np.maximum((decoded | route).sum((1, 2)), 1)
        for s, (reward, dist, target) in before.items():
            if rollout.live[s] and not rollout.is_first[s]:
                rows.append((predicted[s], reward, dist, target, iou[s]))
    rt.close()
    a = np.array(rows)
    bins = []
    for lo, hi in BINS:
        m = (a[:, 2] >= lo) & (a[:, 2] < hi)
        if m.any():
            mean = a[m].mean(axis=0)
            bins.append({
                "metres": [lo, None if np.isinf(hi) else hi], "steps": int(m.sum()),
                "predicted_reward": round(float(mean[0]), 3), "reward": round(float(mean[1]), 3),
                "target_term": round(float(mean[3]), 3), "route_iou": round(float(mean[4]), 3),
            })  # fmt: skip
    print(json.dumps({
        "run": str(args.run), "route_weight": cfg.model.route_weight,
        "updates": json.loads(RunDir(args.run).summary.read_text())["updates"],
        "steps": args.steps, "agent_steps": len(a),
        "reward_correlation": round(float(np.corrcoef(a[:, 0], a[:, 1])[0, 1]), 3),
        "by_route_distance": bins,
    }, indent=2))  # fmt: skip


if __name__ == "__main__":
    main()
