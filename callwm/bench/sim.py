"""callwm bench sim: env, agent and SUMO-only stepping rates on one map, in one run.

``env_steps_per_s`` times ``TrafficEnv.step`` (bicycle agents keeping speed and heading,
or with uniformly random actions: ``--policy``; moveToXY sync, SUMO step, state read, intentions, collisions, TTC, rewards,
vector observations, agents leaving and joining). ``sumo_only_steps_per_s`` steps SUMO
alone on the same network with the same number of vehicles (background + agents, all
SUMO-driven, same respawning): the floor the env's overhead is judged against;
``sumo_read_poses_steps_per_s`` adds reading every vehicle's position, angle and speed. With
``--highway-env`` (needs the ``bench`` extra) highway-env's highway-v0 is timed at the same
vehicle and agent counts and the same 0.1 s step.
"""

from __future__ import annotations

import argparse
import importlib.util
import time
from itertools import count

import numpy as np

from callwm.config import SimConfig
from callwm.errors import UserError
from callwm.progress import track
from callwm.sim import maps
from callwm.sim.env import IDLE, make_env
from callwm.sim.network import read_network
from callwm.sim.session import SumoSession
from callwm.sim.traffic import Traffic


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--vehicles", type=int, default=150, help="background vehicles")
    parser.add_argument("--agents", type=int, default=10, help="learning agents")
    parser.add_argument("--steps", type=int, default=500, help="timed steps per measurement")
    parser.add_argument(
        "--map", default="four_lane", help="built-in or imported map name, or an .xodr file"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--policy", choices=("keep", "random"), default="keep",
        help="agents' actions: keep (speed and heading, so all agents stay on the road) or random",
    )  # fmt: skip
    parser.add_argument(
        "--highway-env", action="store_true", help="also time highway-env (bench extra)"
    )


def _env_rate(cfg: SimConfig, steps: int, seed: int, policy: str) -> dict:
    env = make_env(cfg, seed=seed)
    rng = np.random.default_rng(seed)
    try:
        env.reset(seed=seed)
        agent_steps = 0
        elapsed = 0.0
        for _ in track(range(steps), total=steps, description="env"):
            if policy == "random":
                actions = {a: int(rng.integers(15)) for a in env.agents}
            else:
                actions = dict.fromkeys(env.agents, IDLE)
            t = time.perf_counter()
            env.step(actions)
            elapsed += time.perf_counter() - t
            agent_steps += len(actions)
        w = env.world
        return {
            "env_steps_per_s": steps / elapsed,
            "agent_steps_per_s": agent_steps / elapsed,
            "mean_agents": agent_steps / steps,
            "collisions": w.collisions,
            "teleports": w.teleports,
            "vehicles_present": int(w.state.n),
            "backend": w.session.backend,
        }
    finally:
        env.close()


def _sumo_rate(cfg: SimConfig, steps: int, seed: int) -> dict:
    info = maps.resolve(cfg.map)
    net = read_network(info.net_path, info.name)
    session = SumoSession(info.net_path, seed, cfg.dt, "libsumo")
    try:
        traffic = Traffic(
            session, net, np.random.default_rng(seed), count(), cfg.vehicles + cfg.agents,
            cfg.connected_rate, cfg.waypoints, cfg.waypoint_spacing, cfg.dt, read=False,
        )  # fmt: skip
        traffic.populate()
        for _ in range(cfg.warmup_steps):
            session.step()
            traffic.after_step()
        teleports = 0
        t = time.perf_counter()
        for _ in track(range(steps), total=steps, description="sumo only"):
            session.step()
            traffic.after_step()
            teleports += session.simulation.getStartingTeleportNumber()
        elapsed = time.perf_counter() - t
        # the same, plus reading every vehicle's pose (the three fastest getters): the floor
        # of any env that looks at the state each step
        getters = traffic._getters[:3]
        t = time.perf_counter()
        for _ in track(range(steps), total=steps, description="sumo + read poses"):
            session.step()
            traffic.after_step()
            ids = session.vehicle.getIDList()
            for g in getters:
                [g(v) for v in ids]
        read = time.perf_counter() - t
        return {
            "sumo_only_steps_per_s": steps / elapsed,
            "sumo_read_poses_steps_per_s": steps / read,
            "sumo_only_teleports": teleports,
            "sumo_only_vehicles_present": session.vehicle.getIDCount(),
        }
    finally:
        session.close()


def _highway_env_rate(vehicles: int, agents: int, steps: int, seed: int) -> dict:
    """highway-v0, multi-agent, 0.1 s steps (one physics step each), random meta-actions;
    resets after a crash are not timed."""
    if importlib.util.find_spec("highway_env") is None:
        raise UserError("--highway-env needs highway-env; run: pip install -e '.[bench]'")
    import gymnasium as gym
    import highway_env  # noqa: F401 - registers the envs

    config = {
        "controlled_vehicles": agents,
        "vehicles_count": vehicles,
        "lanes_count": 4,
        "simulation_frequency": 10,
        "policy_frequency": 10,
        "duration": 10**6,
        "action": {"type": "MultiAgentAction", "action_config": {"type": "DiscreteMetaAction"}},
        "observation": {
            "type": "MultiAgentObservation",
            "observation_config": {"type": "Kinematics"},
        },
    }
    env = gym.make("highway-v0", config=config)
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    elapsed, resets = 0.0, 0
    for _ in track(range(steps), total=steps, description="highway-env"):
        action = tuple(int(a) for a in rng.integers(5, size=agents))
        t = time.perf_counter()
        _, _, term, trunc, _ = env.step(action)
        elapsed += time.perf_counter() - t
        if term or trunc:
            resets += 1
            env.reset()
    env.close()
    return {
        "highway_env_steps_per_s": steps / elapsed,
        "highway_env_agent_steps_per_s": steps * agents / elapsed,
        "highway_env_resets": resets,
    }


def run(args: argparse.Namespace) -> dict:
    if args.steps <= 0:
        raise UserError(f"--steps must be positive, got {args.steps}")
    if not 1 <= args.agents <= 32:
        raise UserError(f"--agents must be between 1 and 32, got {args.agents}")
    if args.vehicles < 0:
        raise UserError(f"--vehicles must be >= 0, got {args.vehicles}")
    cfg = SimConfig(
        map=args.map, vehicles=args.vehicles, agents=args.agents, max_steps=args.steps + 1
    )
    out = {"map": args.map, "vehicles": args.vehicles, "agents": args.agents, "steps": args.steps}
    out["policy"] = args.policy
    out.update(_env_rate(cfg, args.steps, args.seed, args.policy))
    out.update(_sumo_rate(cfg, args.steps, args.seed))
    out["env_over_sumo_only"] = out["env_steps_per_s"] / out["sumo_only_steps_per_s"]
    if args.highway_env:
        out.update(_highway_env_rate(args.vehicles, args.agents, args.steps, args.seed))
    return out
