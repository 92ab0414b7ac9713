"""The observer seam: what turns a ``WorldState`` into each agent's observation.

The env calls its observer once per step for all agents together (so an observer can
batch its work); ``sim`` ships a small vector observer, ``bev`` the real BEV observers.
"""

from __future__ import annotations

from typing import Protocol

import gymnasium
import numpy as np

from callwm.sim.world_state import WorldState


class Observer(Protocol):
    def observation_space(self) -> gymnasium.spaces.Space:
        """The space of one agent's observation."""
        ...

    def reset(self, state: WorldState) -> None:
        """Called when the env resets, before the first ``observe``."""
        ...

    def observe(self, state: WorldState) -> dict[int, np.ndarray]:
        """Observations of every agent in ``state``, keyed by the agent's vehicle id."""
        ...
