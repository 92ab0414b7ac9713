"""What a scripted driver reaches under the action table: the ceiling a learner aims at.

    python results/measure_scripted_driver.py [--preset quick] [--steps 400] [--set KEY=VALUE ...]

Every step each agent takes the action that, held for one step and followed by straight
driving at that speed for ``LOOKAHEAD`` steps, keeps its centre closest to its route (sum
of squared distances), plus a cost for being slower than ``CRUISE`` m/s. It sees the route
itself, not the BEV. Prints JSON: the success rate (waypoints reached / due, as
``callwm evaluate`` scores it) over every agent episode on the evaluation traffic seed,
the ends of the episodes, and the same split by the number of lane changes on the route.
"""

from __future__ import annotations

import argparse
import collections
import json

import numpy as np

from callwm.config import load_config
from callwm.marl.evaluate import EVAL_SEED_OFFSET
from callwm.sim import dynamics
from callwm.sim.dynamics import ACTIONS
from callwm.sim.env import agent_name, make_env

LOOKAHEAD = 10  # steps
CRUISE = 12.0  # m/s


def choose(fleet) -> np.ndarray:
    """(A,) the scripted action of every agent of ``fleet`` (callwm.sim.agents.Fleet)."""
    n, k = len(fleet), len(ACTIONS)
    x, y, yaw, v = (np.repeat(a, k) for a in (fleet.x, fleet.y, fleet.yaw, fleet.v))
    accel, steer = np.tile(ACTIONS[:, 0], n), np.tile(ACTIONS[:, 1], n)
    px, py = np.repeat(fleet.path_x, k, axis=0), np.repeat(fleet.path_y, k, axis=0)
    cost = np.zeros(n * k)
    for step in range(LOOKAHEAD):
        x, y, yaw, v = dynamics.step(x, y, yaw, v, accel, steer, 0.1, fleet.car)
        if step == 0:
            steer = np.zeros_like(steer)
        cost += ((px - x[:, None]) ** 2 + (py - y[:, None]) ** 2).min(axis=1)
    cost += np.maximum(CRUISE - v, 0.0)
    return cost.reshape(n, k).argmin(axis=1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="quick")
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = parser.parse_args()
    cfg = load_config(args.preset, overrides=args.set)
    env = make_env(cfg, infos="rich")  # end reasons by name
    env.reset(seed=cfg.seed + EVAL_SEED_OFFSET)
    reached: collections.Counter = collections.Counter()
    due, changes, episodes = {}, {}, []
    for _ in range(args.steps):
        fleet = env.world.fleet
        for vid, route in zip(fleet.ids.tolist(), fleet.routes, strict=True):
            changes[agent_name(vid)] = route.lane_changes
        acts = choose(fleet)
        actions = {agent_name(v): int(a) for v, a in zip(fleet.ids.tolist(), acts, strict=True)}
        _, _, term, trunc, info = env.step({n: a for n, a in actions.items() if n in env.agents})
        for name, i in info.items():
            if "waypoints_due" not in i:
                continue  # joined this step
            reached[name] += i["waypoints_reached"]
            due[name] = i["waypoints_due"]
            if term[name] or trunc[name]:
                episodes.append((name, i["end"]))
        if not env.agents:
            break
    episodes += [(name, None) for name in env.agents]  # cut by the end of the measurement
    env.close()

    def rate(names) -> float:
        return 100.0 * sum(reached[n] for n in names) / max(sum(due[n] for n in names), 1)

    names = [n for n, _ in episodes]
    by_changes = collections.defaultdict(list)
    for n in names:
        by_changes[changes[n]].append(n)
    print(json.dumps({
        "preset": args.preset, "overrides": args.set, "steps": args.steps,
        "lookahead": LOOKAHEAD, "cruise_m_s": CRUISE,
        "success_rate": rate(names), "episodes": len(episodes),
        "ends": collections.Counter(str(e) for _, e in episodes),
        "success_by_lane_changes": {str(c): rate(ns) for c, ns in sorted(by_changes.items())},
    }, indent=2))  # fmt: skip


if __name__ == "__main__":
    main()
