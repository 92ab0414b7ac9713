"""Everything one run needs, wired for its information setting.

``local``, ``full`` and ``oracle`` draw their BEVs from ground truth; ``lss`` and
``lsi`` (CALL) fill the shared channels from neighbours' decoded latents through
``callwm.comm``.
"""

from __future__ import annotations

from dataclasses import dataclass

from callwm.bev.observer import BevObserver, make_observer
from callwm.config import Config
from callwm.dreamer.trainer import Trainer
from callwm.errors import UserError
from callwm.marl.rollout import Rollout
from callwm.sim.dynamics import ACTIONS
from callwm.sim.env import TrafficEnv, make_env


@dataclass
class Runtime:
    cfg: Config
    env: TrafficEnv
    observer: BevObserver
    trainer: Trainer
    rollout: Rollout

    def comm_step(self) -> float:
        """Bytes the scene sends on the channel this step (0 without communication)."""
        return 0.0

    def comm_metrics(self) -> dict[str, float]:
        """Per-step communication scalars (range, prediction error) for the logs."""
        return {}

    def close(self) -> None:
        self.env.close()


def build_runtime(cfg: Config, seed: int, trainer: Trainer | None = None) -> Runtime:
    if cfg.setting in ("lss", "lsi"):
        raise UserError(
            f"setting '{cfg.setting}' needs the communication pipeline, which this build "
            "does not wire into training yet; use local, full or oracle"
        )
    observer = make_observer(cfg)
    env = make_env(cfg, observer=observer, seed=seed)
    channels = observer.observation_space().shape[0]
    if trainer is None:
        trainer = Trainer(cfg.model, channels, len(ACTIONS), seed=seed)
    rollout = Rollout(cfg, env, trainer, None, seed=seed)
    return Runtime(cfg, env, observer, trainer, rollout)
