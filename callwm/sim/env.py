"""The PettingZoo ``ParallelEnv`` over the traffic world.

Agent names are ``agent_<vehicle id>``; agents are numbered in the order they join an
episode, so ``possible_agents`` is the finite list of every name an episode can use
(``sim.agents`` at the start plus at most ``sim.agents`` joins per step). An agent whose
episode ends (collision, off road, destination) is reported terminated once and leaves;
a new agent joins under the next name. At ``sim.max_steps`` every live agent is truncated
and the episode ends. Actions: ``Discrete(15)`` over ``dynamics.ACTIONS``.

Observations come from an ``Observer`` (default: ``VectorObserver``). ``env.world_state``
is the current ``WorldState`` (all vehicles, their waypoints, the road geometry).
"""

from __future__ import annotations

import gymnasium
import numpy as np
from pettingzoo import ParallelEnv

from callwm.config import Config, SimConfig
from callwm.sim.dynamics import ACTIONS
from callwm.sim.observer import Observer
from callwm.sim.vector_observer import VectorObserver
from callwm.sim.world import World
from callwm.sim.world_state import WorldState

IDLE = 7  # action index of (acceleration 0, steering 0), for agents given no action


def agent_name(vehicle_id: int) -> str:
    return f"agent_{vehicle_id}"


def vehicle_id(name: str) -> int:
    return int(name.rsplit("_", 1)[1])


class TrafficEnv(ParallelEnv):
    metadata = {"name": "callwm_traffic_v0", "render_modes": []}

    def __init__(self, cfg: SimConfig, seed: int = 0, observer: Observer | None = None):
        self.cfg = cfg
        self.world = World(cfg)
        self.observer = observer if observer is not None else VectorObserver()
        self.possible_agents = [agent_name(i) for i in range(cfg.agents * (cfg.max_steps + 1))]
        self.agents: list[str] = []
        self._obs_space = self.observer.observation_space()
        self._action_spaces: dict[str, gymnasium.spaces.Space] = {}
        self._seeds = np.random.default_rng(seed)

    def observation_space(self, agent: str) -> gymnasium.spaces.Space:
        return self._obs_space

    def action_space(self, agent: str) -> gymnasium.spaces.Space:
        """One space object per agent (PettingZoo seeds them one by one)."""
        space = self._action_spaces.get(agent)
        if space is None:
            space = self._action_spaces[agent] = gymnasium.spaces.Discrete(len(ACTIONS))
        return space

    @property
    def world_state(self) -> WorldState:
        return self.world.state

    def state_snapshot(self) -> WorldState:
        return self.world.state

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._seeds = np.random.default_rng(seed)
        episode_seed = int(self._seeds.integers(2**31 - 1))
        state = self.world.reset(episode_seed)
        self.observer.reset(state)
        self.agents = [agent_name(i) for i in state.ids[state.agent_rows]]
        obs = self._observe(state)
        infos = {a: {"vehicle_id": vehicle_id(a)} for a in self.agents}
        return obs, infos

    def _observe(self, state: WorldState) -> dict[str, np.ndarray]:
        return {agent_name(k): v for k, v in self.observer.observe(state).items()}

    def step(self, actions: dict[str, int]):
        world = self.world
        ids = world.fleet.ids
        acts = np.array([int(actions.get(agent_name(i), IDLE)) for i in ids.tolist()], np.int64)
        last = world.steps + 1 >= self.cfg.max_steps
        res = world.step(acts, join=not last)
        state = world.state  # holds agents that just left (final pose) and that just joined
        names = [agent_name(i) for i in res.ids.tolist()]
        rewards = {n: float(r) for n, r in zip(names, res.reward, strict=True)}
        terminated = {n: bool(t) for n, t in zip(names, res.terminated, strict=True)}
        truncated = {n: last and not terminated[n] for n in names}
        infos = dict(zip(names, res.info, strict=True))
        obs = self._observe(state)
        self.agents = [] if last else [agent_name(i) for i in world.fleet.ids.tolist()]
        for n in self.agents:
            if n not in rewards:  # joined this step
                rewards[n], terminated[n], truncated[n] = 0.0, False, False
                infos[n] = {"vehicle_id": vehicle_id(n), "joined": True}
        return obs, rewards, terminated, truncated, infos

    def close(self) -> None:
        self.world.close()


def make_env(
    config: Config | SimConfig, observer: Observer | None = None, seed: int | None = None
) -> TrafficEnv:
    """The PettingZoo env for ``config`` (a full ``Config`` or its ``sim`` section)."""
    if isinstance(config, Config):
        seed = config.seed if seed is None else seed
        config = config.sim
    return TrafficEnv(config, seed=0 if seed is None else seed, observer=observer)
