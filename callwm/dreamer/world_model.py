"""The DreamerV3 world model: image encoder/decoder, RSSM, reward and continue heads.

Data convention (the replay's too): frame ``t`` comes with the action that led to it
(``action[t]`` = a_{t-1}, 0 on ``is_first`` frames), the reward of that transition
(``reward[t]`` = r_t) and ``is_terminal[t]``. Images are (C, H, W) uint8 masks, 0/255.

The image loss is a per-pixel Bernoulli log-likelihood (BCE on logits, summed over
pixels), the exact likelihood of binary masks; DreamerV3's MSE on [0, 1] pixels would
treat them as Gaussian and its gradient vanishes for confident wrong pixels.
``pos_weight`` optionally weights the occupied pixels of sparse channels (a vehicle
covers ~2% of a BEV): it trades calibration for recall, so that a small model trained
briefly still marks vehicles instead of predicting empty roads.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn
from torch.nn import functional as F

from callwm.config import ModelConfig
from callwm.dreamer.dists import TwoHot, categorical_kl, free_bits
from callwm.dreamer.nets import MLP, Decoder, Encoder, bce_sum
from callwm.dreamer.protocol import Latent, State
from callwm.dreamer.rssm import RSSM
from callwm.dreamer.sizes import Size


class WorldModel(nn.Module):
    """DreamerV3's world model; satisfies ``callwm.dreamer.protocol.WorldModelProtocol``.

    ``size``, ``channels``, ``image`` and ``actions`` fix the architecture; the loss
    settings (``unimix``, ``free_nats``, ``dyn_scale``, ``rep_scale``) come from ``cfg``
    (default: ``ModelConfig()``).
    """

    def __init__(
        self,
        size: Size,
        channels: int,
        image: int,
        actions: int,
        *,
        cfg: ModelConfig | None = None,
        pos_weight: Sequence[float] | None = None,  # (C,) weight of occupied pixels
    ):
        super().__init__()
        cfg = cfg if cfg is not None else ModelConfig()
        self.channels, self.image, self.actions = channels, image, actions
        self.latent = Latent(stoch=size.stoch, classes=size.classes, deter=size.deter)
        self.free_nats, self.dyn_scale, self.rep_scale = cfg.free_nats, cfg.dyn_scale, cfg.rep_scale
        self.encoder = Encoder(channels, image, size.depth)
        self.rssm = RSSM(size, self.encoder.out_dim, actions, cfg.unimix)
        feat = self.rssm.feat_dim
        self.decoder = Decoder(feat, channels, image, size.depth)
        self.reward = MLP(feat, 255, size.units, size.layers, zero_out=True)
        self.cont = MLP(feat, 1, size.units, size.layers)
        self.twohot = TwoHot(255)
        weight = torch.ones(channels) if pos_weight is None else torch.tensor(pos_weight)
        if weight.shape != (channels,):
            raise ValueError(f"pos_weight needs one weight per channel ({channels})")
        # not persistent: a loss setting, not a parameter (checkpoints stay comparable)
        self.register_buffer("pos_weight", weight.float().view(channels, 1, 1), persistent=False)

    # ------------------------------------------------------------------ inference API

    @property
    def device(self) -> torch.device:
        return self.pos_weight.device

    def embed(self, obs: torch.Tensor) -> torch.Tensor:
        """(..., C, H, W) uint8 -> (..., E)."""
        lead = obs.shape[:-3]
        x = obs.reshape(-1, *obs.shape[-3:]).contiguous(memory_format=torch.channels_last)
        return self.encoder(x).reshape(*lead, -1)

    def initial(self, batch: int) -> State:
        return self.rssm.initial(batch)

    def step(
        self,
        obs: torch.Tensor,
        prev_state: State,
        prev_action: torch.Tensor,
        is_first: torch.Tensor,
        sample: bool = True,
        generator: torch.Generator | None = None,
    ) -> State:
        """One posterior step for a batch of agents.

        obs (B, C, H, W) uint8, prev_action (B,) int (the action that led to obs),
        is_first (B,) bool -> the new posterior state (h (B, D), z (B, S, K)).
        """
        state, _ = self.rssm.obs_step(
            prev_state,
            self.rssm.one_hot(prev_action),
            self.embed(obs),
            is_first.bool(),
            sample,
            generator,
        )
        return state

    def prior_logp(self, h: torch.Tensor) -> torch.Tensor:
        """h (B, D) -> (B, S, K) prior log-probs."""
        return self.rssm.prior_logp(h)

    def posterior_logp(self, obs: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
        """obs (B, C, H, W) uint8 seen with h (B, D) -> (B, S, K) posterior log-probs."""
        return self.rssm.posterior_logp(h, self.embed(obs))

    def recurrent(self, h: torch.Tensor, z: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """h (B, D), z (B, S) int indices, action (B,) int -> the next h (B, D), float32."""
        z = F.one_hot(z.long(), self.rssm.classes).float()
        return self.rssm.recurrent(State(h.float(), z), self.rssm.one_hot(action)).float()

    def decode(self, z: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
        """z (..., S) int indices or (..., S, K) one-hot, h (..., D) -> (..., C, H, W) logits.

        ``torch.sigmoid`` of the result gives the mask probabilities.
        """
        if not z.is_floating_point():
            z = F.one_hot(z.long(), self.rssm.classes).to(h.dtype)
        lead = h.shape[:-1]
        state = State(h.reshape(-1, h.shape[-1]), z.reshape(-1, *z.shape[-2:]))
        return self.decoder(state).reshape(*lead, self.channels, self.image, self.image)

    @torch.no_grad()
    def open_loop(
        self,
        obs: torch.Tensor,
        prev_action: torch.Tensor,
        is_first: torch.Tensor,
        future_action: torch.Tensor,
        sample: bool = False,
        generator: torch.Generator | None = None,
    ) -> dict[str, torch.Tensor]:
        """Filter a context, then imagine K steps ahead under given actions (shapes: see
        ``WorldModelProtocol.open_loop``); the first future action is the one taken at the
        last context frame."""
        post, _, _ = self.rssm.observe(
            self.embed(obs),
            self.rssm.one_hot(prev_action),
            is_first.bool(),
            None,
            sample,
            generator,
        )
        state = post.index((slice(None), -1))
        context = state
        hs, zs = [], []
        for k in range(future_action.shape[1]):
            state = self.rssm.imagine_step(
                state, self.rssm.one_hot(future_action[:, k]), sample, generator
            )
            hs.append(state.h)
            zs.append(state.z)
        h, z = torch.stack(hs, 1), torch.stack(zs, 1)  # (B, K, D), (B, K, S, K)
        return {
            "image": torch.sigmoid(self.decode(z, h).float()),
            "z": z.argmax(-1),
            "h": h,
            "context_z": context.z_indices,
            "context_h": context.h,
        }

    @torch.no_grad()
    def filter_frames(
        self, obs: torch.Tensor, prev_action: torch.Tensor, is_first: torch.Tensor
    ) -> dict[str, torch.Tensor]:
        """Filter real frames with the posterior's mode (no sampling), as ``open_loop``
        filters its context.

        obs (B, T, C, H, W) uint8, prev_action (B, T) int, is_first (B, T) bool. Returns
        ``z`` (B, T, S) the posterior mode's indices after each frame, and ``one_step``
        (B, T, C, H, W) the mask probabilities of each frame predicted one step ahead
        from the frames before it (the prior's mode; on an ``is_first`` frame, from the
        initial state).
        """
        post, _, prior_logp = self.rssm.observe(
            self.embed(obs), self.rssm.one_hot(prev_action), is_first.bool(), None, False
        )
        prior_z = prior_logp.argmax(-1)
        return {
            "z": post.z_indices,
            "one_step": torch.sigmoid(self.decode(prior_z, post.h).float()),
        }

    # ------------------------------------------------------------------ training

    def loss(
        self, batch: dict[str, torch.Tensor], generator: torch.Generator | None = None
    ) -> tuple[torch.Tensor, State, dict[str, float]]:
        """batch: image (B, T, C, H, W) uint8, action (B, T) int, reward (B, T),
        is_first (B, T) bool, is_terminal (B, T) bool -> (loss, posterior, metrics)."""
        image = batch["image"]
        b, t = image.shape[:2]
        post, post_logp, prior_logp = self.rssm.observe(
            self.embed(image),
            self.rssm.one_hot(batch["action"]),
            batch["is_first"].bool(),
            None,
            True,
            generator,
        )
        flat = State(post.h.flatten(0, 1), post.z.flatten(0, 1), post.classes.flatten(0, 1))
        recon = bce_sum(self.decoder(flat), image.reshape(b * t, *image.shape[2:]), self.pos_weight)
        reward = -self.twohot.log_prob(self.reward(flat), batch["reward"].reshape(-1))
        cont_target = 1.0 - batch["is_terminal"].reshape(-1).float()
        cont = F.binary_cross_entropy_with_logits(
            self.cont(flat).squeeze(-1).float(), cont_target, reduction="none"
        )
        post_logp, prior_logp = post_logp.float(), prior_logp.float()
        kl_dyn = categorical_kl(post_logp.detach(), prior_logp).reshape(-1)  # (B*T,)
        kl_rep = categorical_kl(post_logp, prior_logp.detach()).reshape(-1)
        dyn = free_bits(kl_dyn, self.free_nats)
        rep = free_bits(kl_rep, self.free_nats)
        total = (recon + reward + cont + self.dyn_scale * dyn + self.rep_scale * rep).mean()
        metrics = {
            "wm/loss": total.item(),
            "wm/image": recon.mean().item(),
            "wm/reward": reward.mean().item(),
            "wm/cont": cont.mean().item(),
            "wm/kl": kl_dyn.mean().item(),
        }
        return total, post, metrics
