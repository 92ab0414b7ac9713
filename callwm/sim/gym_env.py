"""A single-agent Gymnasium env: one ego vehicle in callwm's traffic world, the background
traffic as it is.

``make_gym_env(config)`` is the world of ``config`` with ``sim.agents`` 1 as a fixed cohort
(``sim.respawn`` false): the episode is the ego's, and ends with it (terminated: collision,
off road, destination; truncated: ``sim.max_steps``). Observations, the ``Discrete(15)``
actions, rewards and the flat infos are the ego's in ``TrafficEnv`` (``callwm.sim.env``);
``reset(seed=...)`` repeats an episode exactly.

Importing this module registers one Gymnasium id per built-in task (``TASKS``):
``gymnasium.make("callwm/FourLane-v0")``, or without the import
``gymnasium.make("callwm.sim.gym_env:callwm/FourLane-v0")``; ``config=`` sets everything
but the road, which the id names.
"""

from __future__ import annotations

import dataclasses

import gymnasium
import numpy as np

from callwm.config import Config, SimConfig
from callwm.sim.env import TrafficEnv, make_env
from callwm.sim.observer import Observer

TASKS = {
    "FourLane": "four_lane",
    "TwoLane": "two_lane",
    "Crossroad": "crossroad",
    "Town04": "town04",
}


class TrafficGymEnv(gymnasium.Env):
    metadata = TrafficEnv.metadata

    def __init__(
        self,
        config: Config | SimConfig | None = None,
        observer: Observer | None = None,
        render_mode: str | None = None,
        map: str | None = None,
    ):
        if config is None:
            config = SimConfig()
        seed = config.seed if isinstance(config, Config) else 0
        sim = config.sim if isinstance(config, Config) else config
        sim = dataclasses.replace(sim, agents=1, respawn=False, map=map or sim.map)
        self.env = make_env(sim, observer=observer, seed=seed, render_mode=render_mode)
        self.metadata = self.env.metadata
        self.render_mode = render_mode
        ego = self.env.possible_agents[0]
        self.observation_space = self.env.observation_space(ego)
        self.action_space = self.env.action_space(ego)
        self._ego = ego

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        obs, infos = self.env.reset(seed=seed, options=options)
        return obs[self._ego], infos[self._ego]

    def step(self, action: int | np.integer | np.ndarray):
        obs, rewards, terminated, truncated, infos = self.env.step({self._ego: action})
        ego = self._ego
        return obs[ego], rewards[ego], terminated[ego], truncated[ego], infos[ego]

    def render(self) -> np.ndarray | None:
        return self.env.render()

    def close(self) -> None:
        self.env.close()


def make_gym_env(
    config: Config | SimConfig | None = None,
    observer: Observer | None = None,
    render_mode: str | None = None,
    map: str | None = None,
) -> TrafficGymEnv:
    """The single-agent env of ``config`` (default ``SimConfig()``), on ``map`` if given
    (else ``sim.map``)."""
    return TrafficGymEnv(config, observer=observer, render_mode=render_mode, map=map)


for _name, _road in TASKS.items():
    gymnasium.register(
        f"callwm/{_name}-v0",
        entry_point="callwm.sim.gym_env:TrafficGymEnv",
        kwargs={"map": _road},
    )
