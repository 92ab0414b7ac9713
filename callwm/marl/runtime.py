"""Everything one run needs, wired for its information setting.

``local``, ``full`` and ``oracle`` draw their BEVs from ground truth; ``lss`` and
``lsi`` (CALL) fill the shared channels from neighbours' decoded latents through
``callwm.comm.LatentFusion``, whose world model is the learner's own.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from callwm.bev.frame import CHANNEL_INDEX, CHANNELS
from callwm.bev.observer import make_observer
from callwm.comm.latent_fusion import LatentFusion
from callwm.config import Config
from callwm.dreamer.trainer import Trainer
from callwm.marl.rollout import Rollout
from callwm.marl.sharing import LatentSharing, NoSharing, OracleSharing, RawBevSharing
from callwm.sim.dynamics import ACTIONS
from callwm.sim.env import TrafficEnv, make_env


@dataclass
class Runtime:
    env: TrafficEnv
    trainer: Trainer
    rollout: Rollout

    def close(self) -> None:
        self.env.close()


# the vehicle channels: the occupancy that prediction accuracy scores and vehicle_weight weights
OCCUPANCY_CHANNELS = (CHANNEL_INDEX["seen"], CHANNEL_INDEX["shared"])


def make_trainer(cfg: Config, seed: int) -> Trainer:
    """The shared agent for BEV observations and the discrete action table."""
    weight = np.ones(len(CHANNELS))
    weight[list(OCCUPANCY_CHANNELS)] = cfg.model.vehicle_weight
    return Trainer(cfg.model, len(CHANNELS), len(ACTIONS), seed=seed, pos_weight=weight.tolist())


def build_runtime(cfg: Config, seed: int, trainer: Trainer | None = None) -> Runtime:
    if trainer is None:
        trainer = make_trainer(cfg, seed)
    fusion = None
    if cfg.setting in ("lss", "lsi"):
        fusion = LatentFusion(cfg, trainer.wm, np.random.default_rng(seed + 7))
        sharing: NoSharing = LatentSharing(fusion)
    elif cfg.setting == "full":
        sharing = RawBevSharing(cfg, len(CHANNELS))
    else:
        sharing = NoSharing()
    observer = make_observer(cfg, fusion=fusion)
    if cfg.setting == "oracle":
        sharing = OracleSharing(cfg, len(CHANNELS), observer)
    env = make_env(cfg, observer=observer, seed=seed)
    rollout = Rollout(cfg, env, trainer, None, seed=seed, sharing=sharing)
    return Runtime(env, trainer, rollout)
