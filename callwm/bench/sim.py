"""callwm bench sim: env, agent and SUMO-only stepping rates on one map, in one run.

``env_steps_per_s`` times ``TrafficEnv.step`` (bicycle agents keeping speed and heading,
or with uniformly random actions: ``--policy``; moveToXY sync, SUMO step, state read,
intentions, collisions, TTC, rewards, vector observations, agents leaving and joining).
``sumo_only_steps_per_s`` steps SUMO alone on the same network with the same number of
vehicles (background + agents, all SUMO-driven, same respawning): the floor the env's
overhead is judged against; ``sumo_read_poses_steps_per_s`` adds reading every vehicle's
position, angle and speed (one getter call per vehicle and variable, the fastest way
libsumo offers). SUMO alone runs in a second process (libsumo holds one simulation per
process), and the three take turns in blocks of BLOCK steps, so load from other work on the
machine that comes and goes hits them alike and their ratio stays comparable. Only the
step calls are timed, in all three. With ``--highway-env`` (needs the ``bench`` extra)
highway-env's highway-v0 is timed at the same vehicle and agent counts and the same 0.1 s
step.
"""

from __future__ import annotations

import argparse
import importlib.util
import multiprocessing
import time
from itertools import count

import numpy as np

from callwm.config import SimConfig
from callwm.errors import UserError
from callwm.progress import track
from callwm.sim import maps
from callwm.sim.dynamics import ACTIONS, IDLE
from callwm.sim.env import make_env
from callwm.sim.network import read_network
from callwm.sim.session import SumoSession
from callwm.sim.traffic import Traffic

BLOCK = 50  # steps the env and SUMO alone take in turn


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--vehicles", type=int, default=150, help="background vehicles")
    parser.add_argument("--agents", type=int, default=10, help="learning agents")
    parser.add_argument("--steps", type=int, default=500, help="timed steps per measurement")
    parser.add_argument(
        "--map",
        default="four_lane",
        help="a name from callwm maps list (e.g. Town04), or an .xodr file",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--policy", choices=("keep", "random"), default="keep",
        help="agents' actions: keep (speed and heading, so all agents stay on the road) or random",
    )  # fmt: skip
    parser.add_argument(
        "--highway-env", action="store_true", help="also time highway-env (bench extra)"
    )


def _rates(cfg: SimConfig, steps: int, seed: int, policy: str) -> dict:
    """The env here and SUMO alone in a child process, BLOCK steps each in turn."""
    ctx = multiprocessing.get_context("spawn")
    conn, child = ctx.Pipe()
    alone = ctx.Process(target=_sumo_alone, args=(child, cfg, seed), daemon=True)
    env = make_env(cfg, seed=seed)
    rng = np.random.default_rng(seed)
    try:
        alone.start()
        env.reset(seed=seed)
        _answer(conn)  # SUMO alone has warmed up too
        elapsed = {"env": 0.0, "sumo": 0.0, "read": 0.0}
        agent_steps = 0
        blocks = range(0, steps, BLOCK)
        for start in track(blocks, total=len(blocks), description="env | SUMO alone | + poses"):
            n = min(BLOCK, steps - start)
            for _ in range(n):
                if policy == "random":
                    actions = {a: int(rng.integers(len(ACTIONS))) for a in env.agents}
                else:
                    actions = dict.fromkeys(env.agents, IDLE)
                t = time.perf_counter()
                env.step(actions)
                elapsed["env"] += time.perf_counter() - t
                agent_steps += len(actions)
            for kind in ("sumo", "read"):
                conn.send((kind, n))
                elapsed[kind] += _answer(conn)
        conn.send(None)
        alone_stats = _answer(conn)
        w = env.world
        return {
            "env_steps_per_s": steps / elapsed["env"],
            "agent_steps_per_s": agent_steps / elapsed["env"],
            "mean_agents": agent_steps / steps,
            "collisions": w.collisions,
            "teleports": w.teleports,
            "vehicles_present": int(w.state.n),
            "backend": w.session.backend,
            "sumo_only_steps_per_s": steps / elapsed["sumo"],
            "sumo_read_poses_steps_per_s": steps / elapsed["read"],
            **alone_stats,
        }
    finally:
        env.close()
        alone.join(timeout=30)
        if alone.is_alive():
            alone.kill()


def _answer(conn):
    """The child's next reply; its failure as a one-line error here."""
    kind, value = conn.recv()
    if kind == "error":
        raise UserError(f"SUMO alone failed: {value}")
    return value


def _sumo_alone(conn, cfg: SimConfig, seed: int) -> None:
    """Child process: SUMO alone with the env's vehicle count (all SUMO-driven), stepping
    when told to: ("sumo", n) or ("read", n) for n steps, replying with their time; None
    to finish (replying with teleports and vehicles present)."""
    try:
        info = maps.resolve(cfg.map)
        net = read_network(info.net_path, info.name)
        session = SumoSession(info.net_path, seed, cfg.dt, "libsumo")
        traffic = Traffic(
            session, net, np.random.default_rng(seed), count(), cfg.vehicles + cfg.agents,
            cfg.connected_rate, cfg.waypoints, cfg.waypoint_spacing, cfg.dt, read=False,
        )  # fmt: skip
        traffic.populate()
        for _ in range(cfg.warmup_steps):
            session.step()
            traffic.after_step()
    except Exception as exc:  # noqa: BLE001 - reported to the parent as one line
        conn.send(("error", str(exc).strip() or type(exc).__name__))
        return
    conn.send(("ok", None))
    getters, teleports = traffic._getters[:3], 0
    while (order := conn.recv()) is not None:
        kind, n = order
        elapsed = 0.0
        for _ in range(n):
            t = time.perf_counter()
            session.step()
            traffic.after_step()
            teleports += session.simulation.getStartingTeleportNumber()
            if kind == "read":  # the floor of any env that looks at the state each step
                ids = session.vehicle.getIDList()
                for g in getters:
                    list(map(g, ids))
            elapsed += time.perf_counter() - t
        conn.send(("ok", elapsed))
    stats = {
        "sumo_only_teleports": teleports,
        "sumo_only_vehicles_present": session.vehicle.getIDCount(),
    }
    session.close()
    conn.send(("ok", stats))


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
    out.update(_rates(cfg, args.steps, args.seed, args.policy))
    out["env_over_sumo_only"] = out["env_steps_per_s"] / out["sumo_only_steps_per_s"]
    if args.highway_env:
        out.update(_highway_env_rate(args.vehicles, args.agents, args.steps, args.seed))
    return out
