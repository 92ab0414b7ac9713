"""callwm's traffic env as a PettingZoo environment module, the entry points PettingZoo's
tools and tests call (``max_cycles_test(callwm.sim.traffic_v0)``,
``render_test(callwm.sim.traffic_v0.env)``):

- ``parallel_env(config=None, max_cycles=None, ...)``: the ``ParallelEnv``; without a
  ``config`` the default road as a fixed cohort (``SimConfig(respawn=False)``), and
  ``max_cycles`` is ``sim.max_steps``;
- ``env(...)``: the same as an AEC env (PettingZoo's ``parallel_to_aec``), one agent acting
  at a time.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

from pettingzoo.utils import parallel_to_aec
from pettingzoo.utils.env import AECEnv

from callwm.config import Config, SimConfig
from callwm.sim.env import TrafficEnv, make_env
from callwm.sim.observer import Observer


def parallel_env(
    config: Config | SimConfig | None = None,
    max_cycles: int | None = None,
    render_mode: str | None = None,
    observer: Observer | None = None,
    seed: int | None = None,
    infos: Literal["flat", "rich"] = "flat",
) -> TrafficEnv:
    if config is None:
        config = SimConfig(respawn=False)
    if max_cycles is not None:
        sim = config.sim if isinstance(config, Config) else config
        sim = dataclasses.replace(sim, max_steps=max_cycles)
        config = dataclasses.replace(config, sim=sim) if isinstance(config, Config) else sim
    return make_env(config, observer=observer, seed=seed, render_mode=render_mode, infos=infos)


def env(**kwargs) -> AECEnv:
    """``parallel_env(**kwargs)`` as an AEC env."""
    return parallel_to_aec(parallel_env(**kwargs))
