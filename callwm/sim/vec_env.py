"""A Stable-Baselines3 ``VecEnv`` over one traffic world: one slot per agent.

Slot i holds one live agent at a time. When its agent ends (collision, off road,
destination) the slot reports ``done`` and the next joining agent takes the slot in
place: the step's observation is that agent's first one, the old agent's last one is in
``infos[i]["terminal_observation"]``, and ``infos[i]["episode"]`` holds the old agent's
return ``r``, length ``l`` and seconds since the env was made ``t`` (what SB3 logs as
``ep_rew_mean`` / ``ep_len_mean``). At ``sim.max_steps`` every live slot is done with
``infos[i]["TimeLimit.truncated"]`` and the world starts its next episode. A slot whose
agent has not joined yet (no free start point) is inactive: observation zeros, reward 0,
never done, ``infos[i]["active"]`` False (it is True for slots with an agent).

The one module of ``callwm.sim`` that needs stable-baselines3 (the ``rl`` extra, and with
it torch); nothing else in callwm imports it.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv

from callwm.config import Config, SimConfig
from callwm.sim.env import TrafficEnv, make_env
from callwm.sim.observer import Observer


class TrafficVecEnv(VecEnv):
    def __init__(self, env: TrafficEnv):
        self.env = env
        n = env.cfg.agents
        first = env.possible_agents[0]
        super().__init__(n, env.observation_space(first), env.action_space(first))
        self.slots: list[str | None] = [None] * n
        self._return = np.zeros(n)
        self._length = np.zeros(n, np.int64)
        self._actions = np.full(n, 0, np.int64)
        self._start = time.monotonic()

    # ------------------------------------------------------------ episodes

    def reset(self) -> np.ndarray:
        obs, _ = self.env.reset(seed=self._seeds[0], options=self._options[0] or None)
        self._reset_seeds()
        self._reset_options()
        self.slots = [None] * self.num_envs
        self._take_slots(self.env.agents)
        self.reset_infos = [{"active": s is not None} for s in self.slots]
        return self._observations(obs)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions).reshape(self.num_envs)

    def step_wait(self):
        n = self.num_envs
        chosen = zip(self.slots, self._actions.tolist(), strict=True)
        acts = {s: int(a) for s, a in chosen if s is not None}
        obs, rewards, term, trunc, step_infos = self.env.step(acts)
        reward = np.zeros(n, np.float32)
        done = np.zeros(n, bool)
        infos: list[dict[str, Any]] = [{} for _ in range(n)]
        for i, name in enumerate(self.slots):
            if name is None:
                continue
            reward[i] = rewards[name]
            self._return[i] += rewards[name]
            self._length[i] += 1
            infos[i] = dict(step_infos[name])
            if term[name] or trunc[name]:
                done[i] = True
                infos[i]["terminal_observation"] = obs[name]
                infos[i]["TimeLimit.truncated"] = bool(trunc[name] and not term[name])
                infos[i]["episode"] = {
                    "r": float(self._return[i]),
                    "l": int(self._length[i]),
                    "t": round(time.monotonic() - self._start, 6),
                }
                self.slots[i] = None
        if not self.env.agents:  # the world's episode ended: the next one starts
            obs, _ = self.env.reset()
            self.slots = [None] * n
        self._take_slots([a for a in self.env.agents if a not in self.slots])
        for i, name in enumerate(self.slots):
            infos[i]["active"] = name is not None
        return self._observations(obs), reward, done, infos

    def _take_slots(self, names: list[str]) -> None:
        """Agents that joined take the free slots, lowest first."""
        free = [i for i, s in enumerate(self.slots) if s is None]
        for i, name in zip(free, names, strict=False):
            self.slots[i] = name
            self._return[i], self._length[i] = 0.0, 0

    def _observations(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        space = self.observation_space
        out = np.zeros((self.num_envs, *space.shape), space.dtype)
        for i, name in enumerate(self.slots):
            if name is not None:
                out[i] = obs[name]
        return out

    def close(self) -> None:
        self.env.close()

    def render(self, mode: str | None = None) -> np.ndarray | None:
        """The world's picture (one for all slots; see ``TrafficEnv.render``)."""
        return self.env.render()

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [self.env.render()]

    # ------------------------------------------------------------ VecEnv attribute access

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        """The world's attribute, once per slot asked for (every slot shares the world)."""
        return [getattr(self.env, attr_name)] * len(list(self._get_indices(indices)))

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        setattr(self.env, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs):
        result = getattr(self.env, method_name)(*method_args, **method_kwargs)
        return [result] * len(list(self._get_indices(indices)))

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False] * len(list(self._get_indices(indices)))


def make_vec_env(
    config: Config | SimConfig,
    observer: Observer | None = None,
    seed: int | None = None,
    render_mode: str | None = None,
) -> TrafficVecEnv:
    """The SB3 vector env for ``config``: ``sim.agents`` slots over one world (see the
    module docstring); ``observer`` as for ``make_env`` (a ``callwm.bev`` observer gives
    image observations for ``CnnPolicy``)."""
    return TrafficVecEnv(make_env(config, observer=observer, seed=seed, render_mode=render_mode))
