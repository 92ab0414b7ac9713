"""Which waypoints a trained run's policy misses: by the lane changes on the route, and how
its episodes end.

    python -m scripts.measure.policy_misses RUN_DIR [--steps 400] [--idle]

Drives the run's policy mode (its ``model.pt``, the selected policy where the run
selected one) on the evaluation traffic seed, as ``callwm evaluate`` does. Prints JSON:
the success rate (waypoints reached / due, as ``callwm evaluate`` scores it) over every
agent episode, the same split by the number of lane changes on the episode's route and
by how the episode ended (destination, collision, offroad, or null: at the time limit or
still driving when the measurement ends), with the episodes of each group, and every
collision: what the agent hit (another learning agent or a background vehicle), where it
was in the agent's frame the step before (metres ahead and to the left), whether the
agent's own sensor saw it then (range, field of view, occlusion) and both speeds.
With ``--idle`` every agent keeps its lane and speed instead (the idle action): the level
the policy has to beat, with the same seed, steps and scoring.
"""

from __future__ import annotations

import argparse
import collections
import json
import pathlib

import numpy as np

from callwm.bev.visibility import Sensor, visible
from callwm.layout import RunDir
from callwm.marl.evaluate import evaluation_runtime
from callwm.sim.dynamics import IDLE
from callwm.sim.env import agent_name, vehicle_id
from callwm.sim.pairs import agent_view


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=pathlib.Path)
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--idle", action="store_true", help="drive the idle action")
    args = parser.parse_args()
    cfg, rt = evaluation_runtime(args.run)
    sensor = Sensor.from_config(cfg.bev)
    env_step = rt.env.step
    live: dict[str, dict] = {}  # agent name -> its episode so far
    episodes: list[dict] = []
    collisions: list[dict] = []

    def step(actions):
        fleet, before = rt.env.world.fleet, rt.env.world.state
        for vid, route in zip(fleet.ids.tolist(), fleet.routes, strict=True):
            live.setdefault(agent_name(vid), {"changes": route.lane_changes, "reached": 0})
        out = env_step(actions)
        _, _, term, trunc, info = out
        for name, i in info.items():
            if name in live and "waypoints_due" in i:
                live[name]["reached"] += i["waypoints_reached"]
                # an episode that ended (not cut) is scored on its whole route
                live[name]["due"] = i["waypoints_total" if term[name] else "waypoints_due"]
                if term[name] or trunc[name]:
                    episodes.append({**live.pop(name), "end": i["end"]})
                if i.get("end") == "collision":
                    collisions.append(nearest(before, vehicle_id(name), sensor))
        return out

    rt.env.step = step
    for _ in range(args.steps):
        rt.rollout.step(explore=False, fixed=IDLE if args.idle else None)
    rt.close()
    episodes += [{**e, "end": None} for e in live.values() if "due" in e]

    def split(key) -> dict[str, dict]:
        groups = collections.defaultdict(list)
        for e in episodes:
            groups[str(e[key])].append(e)
        return {k: rate(es) for k, es in sorted(groups.items())}

    def rate(es) -> dict:
        reached = sum(min(e["reached"], max(e["due"], 1)) for e in es)
        due = sum(max(e["due"], 1) for e in es)
        return {"episodes": len(es), "success_rate": round(100.0 * reached / max(due, 1), 1)}

    summary = json.loads(RunDir(args.run).summary.read_text())
    print(json.dumps({
        "run": str(args.run), "updates": summary.get("selected_updates", summary["updates"]),
        "steps": args.steps, "policy": "idle" if args.idle else "model", **rate(episodes),
        "by_lane_changes": split("changes"), "by_end": split("end"), "collisions": collisions,
    }, indent=2))  # fmt: skip


def nearest(state, vid: int, sensor: Sensor) -> dict:
    """The vehicle nearest to agent ``vid`` in ``state`` (the step before its collision):
    a learning agent or not, its position in the agent's frame, whether the agent's own
    ``sensor`` sees it, and both speeds."""
    k = int(np.flatnonzero(state.ids == vid)[0])
    view = agent_view(state.pos[k : k + 1], state.yaw[k : k + 1], state.pos)
    ahead, left = view.ahead[0], view.lateral[0]
    dist2 = view.dist2[0]
    dist2[k] = np.inf
    j = int(np.argmin(dist2))
    return {
        "with": "agent" if state.is_agent[j] else "vehicle",
        "ahead_m": round(float(ahead[j]), 1), "left_m": round(float(left[j]), 1),
        "seen": bool(visible(state, np.array([k]), sensor)[0, j]),
        "speed": round(float(state.speed[k]), 1), "other_speed": round(float(state.speed[j]), 1),
    }  # fmt: skip


if __name__ == "__main__":
    main()
