"""Everything one run needs, wired for its information setting (``callwm.settings``).

A setting whose view is ``link`` (``lss``, ``lsi`` = CALL, ``local_wp``) fills its
shared channels from received messages through ``callwm.comm.latent_fusion.LatentFusion``,
whose world model is the learner's own; the others draw their BEVs from ground truth.
The setting's ``sends`` picks the metering (``callwm.marl.metering.make_metering``), its
``view`` the sharing side the rollout steers (``callwm.comm.sharing.make_sharing``).
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from callwm.bev.frame import CHANNEL_INDEX, CHANNELS, OCCUPANCY_CHANNELS
from callwm.bev.observer import make_observer
from callwm.comm.hetero_fusion import HeteroFusion
from callwm.comm.latent_fusion import LatentFusion
from callwm.comm.sharing import make_sharing
from callwm.config import Config
from callwm.dreamer.protocol import AgentProtocol, WorldModelProtocol
from callwm.dreamer.trainer import Trainer
from callwm.dreamer.world_model import WorldModel
from callwm.marl.groups import agent_groups
from callwm.marl.metering import make_metering
from callwm.marl.rollout import Rollout
from callwm.registry import AGENTS
from callwm.settings import setting_named
from callwm.sim.dynamics import ACTIONS
from callwm.sim.env import TrafficEnv, make_env

Agents = AgentProtocol | tuple[AgentProtocol, ...]  # one agent, or one per group


@dataclass
class Runtime:
    env: TrafficEnv
    trainers: tuple[AgentProtocol, ...]  # one per group (callwm.marl.groups)
    rollout: Rollout

    @property
    def trainer(self) -> AgentProtocol:
        """The first group's agent: every agent's without ``model.groups``."""
        return self.trainers[0]

    def close(self) -> None:
        self.env.close()


def dreamerv3(cfg: Config, seed: int, world_model: Callable[..., WorldModel] = WorldModel):
    """The shipped agent, ``model.agent: dreamerv3``; ``world_model``: its model class."""
    weight = np.ones(len(CHANNELS))
    weight[list(OCCUPANCY_CHANNELS)] = cfg.model.vehicle_weight
    weight[CHANNEL_INDEX["ego_route"]] = cfg.model.route_weight
    return Trainer(
        cfg.model,
        channels=len(CHANNELS),
        actions=len(ACTIONS),
        seed=seed,
        pos_weight=weight.tolist(),
        world_model=world_model,
    )


def make_trainer(
    cfg: Config, seed: int, world_model: Callable[..., WorldModelProtocol] | None = None
) -> AgentProtocol:
    """The shared agent for BEV observations and the discrete action table: the one place
    that builds the agent, from the factory ``(config, seed) -> agent`` that
    ``callwm.registry.AGENTS`` holds under ``model.agent``. ``world_model`` (a world model
    class) goes to the factory as its ``world_model`` argument; the DreamerV3 agent
    takes one (see ``Trainer``), an agent whose factory takes none refuses it."""
    factory = AGENTS[cfg.model.agent]
    if world_model is None:
        return factory(cfg, seed)
    if "world_model" not in inspect.signature(factory).parameters:
        raise TypeError(
            f"agent {cfg.model.agent!r} takes no world_model: its factory has no such argument"
        )
    return factory(cfg, seed, world_model=world_model)


def make_trainers(cfg: Config, seed: int) -> tuple[AgentProtocol, ...]:
    """One agent per group of ``cfg`` (``callwm.marl.groups``), each built from its
    group's config by ``make_trainer``; without ``model.groups``, ``make_trainer(cfg, seed)``."""
    return tuple(make_trainer(g.cfg, g.agent_seed(seed)) for g in agent_groups(cfg))


def as_agents(agents: Agents) -> tuple[AgentProtocol, ...]:
    """``agents`` as one per group: a single agent is the one group's."""
    return agents if isinstance(agents, tuple) else (agents,)


def build_runtime(cfg: Config, seed: int, trainer: Agents | None = None) -> Runtime:
    """The env, its observer, metering and sharing for ``cfg.setting``, and a rollout of
    ``trainer`` (one agent per group; default: ``make_trainers``) in it. A setting that
    fuses received latents does it with the first group's world model (config allows such
    a setting with one group only), but ``hetero``, with each group's own
    (``callwm.comm.hetero_fusion``)."""
    trainers = make_trainers(cfg, seed) if trainer is None else as_agents(trainer)
    fusion, spec, rng = None, setting_named(cfg.setting), np.random.default_rng(seed + 7)
    if spec.bev_across_groups:
        fusion = HeteroFusion(cfg, [t.wm for t in trainers], rng)
    elif spec.view == "link":
        fusion = LatentFusion(cfg, trainers[0].wm, rng)
    observer = make_observer(cfg, fusion=fusion)
    metering = make_metering(cfg, observer, fusion)
    sharing = make_sharing(observer, fusion)
    env = make_env(cfg, observer=observer, seed=seed, infos="rich")
    rollout = Rollout(cfg, env, trainers, seed=seed, metering=metering, sharing=sharing)
    return Runtime(env, trainers, rollout)
