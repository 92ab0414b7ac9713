"""callwm bench bev: BEV rasters per second, and env steps per second with BEV observations.

``env_steps_per_s``: the full env loop (SUMO, agents, every agent's BEV) with idle actions;
``env_steps_per_s_vector`` is the same loop with the sim's small vector observer, the
ceiling that SUMO and the agents leave for the BEV.
``bev_per_s``: rasters per second (all channels, visibility included) over the world
states that loop recorded, timed apart from SUMO, for the chosen setting; the
``bev_per_s_<setting>`` keys give every ground-truth setting on the same states.
Each figure is the best of ``--repeats`` rounds (the machine may be shared).
"""

from __future__ import annotations

import argparse
import dataclasses
import time

from callwm.bev.observer import BevObserver, make_observer
from callwm.errors import UserError
from callwm.options import config_arguments, config_from_args
from callwm.settings import ground_truth_settings
from callwm.sim.env import make_env
from callwm.sim.vector_observer import VectorObserver
from callwm.sim.world_state import WorldState


def add_arguments(parser: argparse.ArgumentParser) -> None:
    config_arguments(parser)
    parser.add_argument("--agents", type=int, default=10, help="agents (default 10)")
    parser.add_argument("--vehicles", type=int, default=150, help="background vehicles")
    parser.add_argument("--size", type=int, default=128, help="BEV pixels per side")
    parser.add_argument("--setting", default="local", choices=ground_truth_settings())
    parser.add_argument("--steps", type=int, default=60, help="env steps per round")
    parser.add_argument("--repeats", type=int, default=5, help="rounds; the best counts")


def _env_rounds(cfg, observer, steps: int, repeats: int) -> tuple[float, list[WorldState]]:
    """Best env steps/s over the rounds, and every state the rounds produced."""
    env = make_env(cfg, observer=observer)
    try:
        env.reset(seed=cfg.seed)
        for _ in range(10):  # let the agents join and traffic settle
            env.step({})
        best, states = 0.0, []
        for _ in range(repeats):
            elapsed = 0.0
            for _ in range(steps):
                if not env.agents:
                    env.reset()
                start = time.perf_counter()
                env.step({})
                elapsed += time.perf_counter() - start
                states.append(env.world_state)
            best = max(best, steps / elapsed)
        return best, states
    finally:
        env.close()


def _rasters_per_s(observer: BevObserver, states: list[WorldState], repeats: int) -> float:
    observer.reset(states[0])
    rasters = sum(s.agent_rows.size for s in states)
    best = 0.0
    for _ in range(repeats):
        start = time.perf_counter()
        for s in states:
            observer.observe(s)
        best = max(best, rasters / (time.perf_counter() - start))
    return best


def run(args: argparse.Namespace) -> dict:
    if args.steps <= 0 or args.repeats <= 0:
        raise UserError("--steps and --repeats must be positive")
    args.overrides = [
        *args.overrides,
        f"sim.agents={args.agents}",
        f"sim.vehicles={args.vehicles}",
        f"bev.size={args.size}",
        f"setting={args.setting}",
    ]
    cfg = config_from_args(args)
    env_rate, states = _env_rounds(cfg, make_observer(cfg), args.steps, args.repeats)
    vector_rate, _ = _env_rounds(cfg, VectorObserver(), args.steps, args.repeats)
    result = {
        "env_steps_per_s": round(env_rate, 1),
        "env_steps_per_s_vector": round(vector_rate, 1),
        "agents_per_step": round(sum(s.agent_rows.size for s in states) / len(states), 2),
        "vehicles_per_step": round(sum(s.n for s in states) / len(states), 1),
        "size": cfg.bev.size,
        "setting": args.setting,
        "map": cfg.sim.map,
    }
    for setting in ground_truth_settings():
        observer = make_observer(dataclasses.replace(cfg, setting=setting))
        result[f"bev_per_s_{setting}"] = round(_rasters_per_s(observer, states, args.repeats))
    result["bev_per_s"] = result[f"bev_per_s_{args.setting}"]
    return result
