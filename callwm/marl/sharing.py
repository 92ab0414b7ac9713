"""The communication side of the loop, one kind per information setting.

- ``lss`` / ``lsi``: ``LatentSharing`` drives ``callwm.comm.LatentFusion`` (the observer's
  fusion): it feeds the range policy each agent's prediction error, tells the senders the
  actions taken, and meters the bytes the channel carried.
- ``full``: ``RawBevSharing`` meters what sharing every raw BEV would cost (every
  connected vehicle within the BEV window of some agent sends its C x H x W masks).
- ``local`` and ``oracle``: ``NoSharing`` (oracle views come from ground truth; nothing
  is sent).

Prediction error (paper, "Prediction-Accuracy-Driven Information Sharing"): at every step
the world model's one-step prediction of the agent's latent state (the prior from h_t)
is compared with the actual posterior z_t; ``comm.error`` picks the measure
(``callwm.comm.error``): ``latent`` = ||z_hat - z|| over the 32 one-hot latents, or
``bev`` = the mean absolute pixel error (0-255) of the decoded prediction against the
BEV the agent then received. The intention term of the latent error is zero here: an
agent's planned waypoints are fixed between replans, so its own prediction of them is
exact (see README, "Training").
"""

from __future__ import annotations

import numpy as np
import torch

from callwm.comm.bev_message import BevCodec
from callwm.comm.error import bev_error, latent_error
from callwm.comm.latent_fusion import LatentFusion
from callwm.comm.sharing import within_reach
from callwm.config import Config
from callwm.dreamer.rssm import State
from callwm.dreamer.world_model import WorldModel
from callwm.sim.world_state import WorldState


@torch.inference_mode()
def prediction_errors(wm: WorldModel, state: State, obs: np.ndarray, measure: str) -> np.ndarray:
    """(A,) one-step prediction errors of posterior ``state`` (A,) given obs (A, C, H, W)."""
    prior = wm.rssm.prior_logp(state.h)  # (A, S, K)
    if measure == "latent":
        probs = prior.float().exp().cpu().numpy()
        z = state.z.float().argmax(-1).cpu().numpy()  # (A, S)
        none = np.zeros((len(z), 1, 2))
        return latent_error(probs, z, none, none, np.zeros((len(z), 1), bool))
    mode = torch.nn.functional.one_hot(prior.argmax(-1), prior.shape[-1]).to(state.h.dtype)
    pred = torch.sigmoid(wm.decode(mode, state.h).float()) * 255.0
    return bev_error(pred.cpu().numpy(), obs)


class NoSharing:
    measure = "latent"

    def __init__(self) -> None:
        self.last_errors = np.zeros(0)  # (A,) the latest prediction errors

    def reset(self) -> None:
        """A new episode starts (called before the env resets)."""

    def observe_errors(self, ids: np.ndarray, errors: np.ndarray) -> None:
        self.last_errors = errors

    def set_actions(self, actions: dict[int, int]) -> None:
        pass

    def step_bytes(self, state: WorldState) -> float:
        return 0.0

    def metrics(self) -> dict[str, float]:
        if not np.isfinite(self.last_errors).any():
            return {}
        return {"comm/pred_error": float(np.nanmean(self.last_errors))}


class LatentSharing(NoSharing):
    def __init__(self, cfg: Config, fusion: LatentFusion):
        super().__init__()
        self.fusion = fusion
        self.measure = cfg.comm.error
        self._on_air = 0
        self._ranges = np.zeros(0)

    def reset(self) -> None:
        self.fusion.reset()

    def observe_errors(self, ids: np.ndarray, errors: np.ndarray) -> None:
        super().observe_errors(ids, errors)
        self._ranges = self.fusion.observe_errors(ids, errors)

    def set_actions(self, actions: dict[int, int]) -> None:
        self.fusion.set_actions(actions)

    def step_bytes(self, state: WorldState) -> float:
        on_air = self.fusion.sharing.meter.on_air
        sent, self._on_air = on_air - self._on_air, on_air
        return float(sent)

    def metrics(self) -> dict[str, float]:
        out = super().metrics()
        if len(self._ranges):
            finite = self._ranges[np.isfinite(self._ranges)]
            if len(finite):
                out["comm/range"] = float(finite.mean())
        out["comm/rejected"] = float(sum(self.fusion.sharing.rejected.values()))
        return out


class RawBevSharing(NoSharing):
    def __init__(self, cfg: Config, channels: int):
        super().__init__()
        b = cfg.bev
        self.codec = BevCodec((channels, b.size, b.size), keyring=None)
        self.message = sum(self.codec.sizes.values())
        self.radius = b.meters  # a vehicle whose BEV window can overlap an agent's

    def step_bytes(self, state: WorldState) -> float:
        return float(int(within_reach(state, self.radius).sum()) * self.message)
