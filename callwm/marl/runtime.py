"""Everything one run needs, wired for its information setting (``callwm.settings``).

A setting whose view is ``link`` (``lss``, ``lsi`` = CALL, ``local_wp``) fills its
shared channels from received messages through ``callwm.comm.latent_fusion.LatentFusion``,
whose world model is the learner's own; the others draw their BEVs from ground truth.
The setting's ``sends`` picks the metering (``callwm.marl.metering.make_metering``), its
``view`` the sharing side the rollout steers (``callwm.comm.sharing.make_sharing``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from callwm.bev.frame import CHANNEL_INDEX, CHANNELS, OCCUPANCY_CHANNELS
from callwm.bev.observer import make_observer
from callwm.comm.latent_fusion import LatentFusion
from callwm.comm.sharing import make_sharing
from callwm.config import Config
from callwm.dreamer.protocol import AgentProtocol
from callwm.dreamer.trainer import Trainer
from callwm.dreamer.world_model import WorldModel
from callwm.errors import UserError
from callwm.marl.metering import make_metering
from callwm.marl.rollout import Rollout
from callwm.settings import setting_named
from callwm.sim.dynamics import ACTIONS
from callwm.sim.env import TrafficEnv, make_env


@dataclass
class Runtime:
    env: TrafficEnv
    trainer: AgentProtocol
    rollout: Rollout

    def close(self) -> None:
        self.env.close()


AgentFactory = Callable[[Config, int], AgentProtocol]  # (config, seed) -> a fresh agent


def _dreamerv3(cfg: Config, seed: int, world_model: Callable[..., WorldModel] = WorldModel):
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


# model.agent -> the factory of that agent; register_agent adds one
AGENTS: dict[str, AgentFactory] = {"dreamerv3": _dreamerv3}


def register_agent(name: str, factory: AgentFactory) -> None:
    """Make ``factory`` the agent of ``model.agent: name`` (train, evaluate, workers)."""
    AGENTS[name] = factory


def make_trainer(
    cfg: Config, seed: int, world_model: Callable[..., WorldModel] = WorldModel
) -> AgentProtocol:
    """The shared agent for BEV observations and the discrete action table: the one place
    that builds the agent, ``model.agent`` of ``AGENTS``. The DreamerV3 agent takes another
    world model class as ``world_model`` (see ``Trainer``)."""
    name = cfg.model.agent
    if name not in AGENTS:
        raise UserError(
            f"unknown agent model.agent={name!r}; registered: {', '.join(sorted(AGENTS))} "
            "(callwm.marl.runtime.register_agent adds one)"
        )
    if name == "dreamerv3":
        return _dreamerv3(cfg, seed, world_model)
    return AGENTS[name](cfg, seed)


def build_runtime(cfg: Config, seed: int, trainer: AgentProtocol | None = None) -> Runtime:
    """The env, its observer, metering and sharing for ``cfg.setting``, and a rollout of
    ``trainer`` (default: ``make_trainer``) in it."""
    if trainer is None:
        trainer = make_trainer(cfg, seed)
    fusion = None
    if setting_named(cfg.setting).view == "link":
        fusion = LatentFusion(cfg, trainer.wm, np.random.default_rng(seed + 7))
    observer = make_observer(cfg, fusion=fusion)
    metering = make_metering(cfg, observer, fusion)
    sharing = make_sharing(observer, fusion)
    env = make_env(cfg, observer=observer, seed=seed, infos="rich")
    rollout = Rollout(cfg, env, trainer, None, seed=seed, metering=metering, sharing=sharing)
    return Runtime(env, trainer, rollout)
