"""Agent groups (``model.groups``): agent slots that share one model, each group its own.

A group takes the next ``agents`` slots in order and has its own agent (world model and
actor-critic, built by ``callwm.marl.runtime.make_trainers`` from the group's config) and
its own replay: the rollout acts each group's slots with its agent, the learner puts each
slot's transitions into its group's replay and updates each group on its own. Without
``model.groups`` a run is one group of every slot in the run's own config, today's
homogeneous case; one group of every slot is the same run, bit for bit.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from callwm.config import Config, ModelGroup

MODEL_KEYS = ("agent", "size", "wm_lr", "actor_lr", "critic_lr")  # a group's model section


@dataclass(frozen=True)
class AgentGroup:
    index: int
    slots: slice  # its agent slots
    cfg: Config  # the run's config with the group's model
    seed: int | None  # its agent's own seed (model.groups[i].seed)

    @property
    def agents(self) -> int:
        return self.slots.stop - self.slots.start

    @property
    def replay_capacity(self) -> int:
        """Its share of ``train.replay_capacity``, by its slots."""
        cfg = self.cfg
        return cfg.train.replay_capacity * self.agents // cfg.sim.agents

    def holds(self, slots: np.ndarray) -> np.ndarray:
        """Which of the agent ``slots`` are the group's."""
        return (slots >= self.slots.start) & (slots < self.slots.stop)

    def agent_seed(self, seed: int) -> int:
        """Its agent's seed in a runtime of ``seed``: its own, else ``seed`` plus its index."""
        return seed + self.index if self.seed is None else self.seed


def agent_groups(cfg: Config) -> tuple[AgentGroup, ...]:
    """The groups of ``cfg``, in slot order; without ``model.groups``, one of every slot."""
    if not cfg.model.groups:
        return (AgentGroup(0, slice(0, cfg.sim.agents), cfg, None),)
    groups, start = [], 0
    for i, group in enumerate(cfg.model.groups):
        stop = start + group.agents
        groups.append(AgentGroup(i, slice(start, stop), _group_config(cfg, group), group.seed))
        start = stop
    return tuple(groups)


def _group_config(cfg: Config, group: ModelGroup) -> Config:
    model = {k: getattr(group, k) for k in MODEL_KEYS if getattr(group, k) is not None}
    return dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, groups=(), **model))


def group_of_slot(cfg: Config) -> np.ndarray:
    """(A,) the group index of every agent slot."""
    out = np.zeros(cfg.sim.agents, np.int64)
    for group in agent_groups(cfg):
        out[group.slots] = group.index
    return out
