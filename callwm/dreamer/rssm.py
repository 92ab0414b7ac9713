"""Recurrent state-space model: LayerNorm GRU + 32x32 categorical latents.

A state (``callwm.dreamer.protocol.State``) is ``h`` (deterministic GRU state, (B, D)) and
``z`` (stochastic one-hot latents, (B, S, K)); its feature vector is ``concat(h, flatten(z))``. Every frame comes with the
action that led to it (``prev_action``), and ``is_first`` frames restart from the
learned initial state with a zero action.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

from callwm.dreamer.dists import (
    mode_classes,
    sample_classes,
    sample_unimix,
    unimix_logits,
    unimix_probs,
)
from callwm.dreamer.nets import StepLinear, dense, init_weights, onehot_linear, weight_columns
from callwm.dreamer.protocol import State
from callwm.dreamer.sizes import Size


class RSSM(nn.Module):
    def __init__(self, size: Size, embed: int, actions: int, unimix: float):
        super().__init__()
        d, u, s, k = size.deter, size.units, size.stoch, size.classes
        self.deter, self.stoch, self.classes, self.actions = d, s, k, actions
        self.unimix = unimix
        self.img_in = dense(s * k + actions, u)
        self.gru = nn.Linear(u + d, 3 * d, bias=False)  # LayerNorm GRU: one matmul
        self.gru_norm = nn.LayerNorm(3 * d, eps=1e-3)
        shift = torch.cat([torch.zeros(2 * d), torch.ones(d)])  # the update gate's -1
        self.register_buffer("update_shift", shift, persistent=False)
        self.img_out = dense(d, u)
        self.img_logits = nn.Linear(u, s * k)
        # obs_out(concat(h, embed)) split in two so the embed half runs batched over time
        self.obs_h = nn.Linear(d, u, bias=False)
        self.obs_e = nn.Linear(embed, u, bias=False)
        self.obs_norm = nn.Sequential(nn.LayerNorm(u, eps=1e-3), nn.SiLU())
        self.obs_logits = nn.Linear(u, s * k)
        self.h0 = nn.Parameter(torch.zeros(d))  # learned initial state: h = tanh(h0)
        init_weights(self)

    @property
    def feat_dim(self) -> int:
        return self.deter + self.stoch * self.classes

    # ------------------------------------------------------------------ pieces

    def _logp(self, x: torch.Tensor) -> torch.Tensor:
        """(..., S*K) logits -> (..., S, K) unimix log-probabilities."""
        return unimix_logits(x.unflatten(-1, (self.stoch, self.classes)), self.unimix)

    def _latent(
        self, x: torch.Tensor, sample: bool, generator=None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """(..., S*K) logits -> z (..., S, K) one-hot drawn from their unimix
        probabilities (their mode, unless ``sample``) and its classes (..., S)."""
        x = x.unflatten(-1, (self.stoch, self.classes))
        if sample and not (x.requires_grad and torch.is_grad_enabled()):
            return sample_unimix(x, self.unimix, generator)
        probs, _ = unimix_probs(x, self.unimix, False)
        return sample_classes(probs, generator) if sample else mode_classes(probs)

    def prior_logp(self, h: torch.Tensor) -> torch.Tensor:
        """(..., D) -> (..., S, K) prior log-probs."""
        return self._logp(self.img_logits(self.img_out(h)))

    def posterior_logp(self, h: torch.Tensor, embed: torch.Tensor) -> torch.Tensor:
        """h (..., D), embed (..., E) -> (..., S, K) posterior log-probs."""
        return self._logp(self.obs_logits(self.obs_norm(self.obs_h(h) + self.obs_e(embed))))

    def initial(self, batch: int) -> State:
        """The learned initial state: h = tanh(h0), z = mode of its prior."""
        h = torch.tanh(self.h0).expand(batch, -1)
        z, classes = mode_classes(self.prior_logp(h))
        return State(h, z, classes)

    def recurrent(self, prev: State, prev_action: torch.Tensor) -> torch.Tensor:
        """h_t = GRU(h_{t-1}, z_{t-1}, a_{t-1}); prev_action (B, A) one-hot -> (B, D)."""
        # img_in(concat(flatten(z), action)), the one-hot z part by lookup
        linear, norm, act = self.img_in
        sk = self.stoch * self.classes
        a = F.linear(prev_action, weight_columns(linear, sk, sk + self.actions))
        x = act(norm(onehot_linear(linear, prev.z, 0, prev.classes) + a))
        return self._gru(self.gru(torch.cat([x, prev.h], -1)), prev.h)

    def _gru(
        self, gates: torch.Tensor, h: torch.Tensor, bias: torch.Tensor | None = None
    ) -> torch.Tensor:
        """(B, 3D) GRU matmul output, h (B, D) -> the next h (B, D). The gates and h stay
        float32 under bf16 autocast: h is summed over many steps. ``bias``: the norm's
        bias with the update gate's -1 (``self.gru_bias()``), where a loop has it."""
        d, norm = self.deter, self.gru_norm
        bias = self.gru_bias() if bias is None else bias
        x = F.layer_norm(gates.float(), norm.normalized_shape, norm.weight, bias, norm.eps)
        reset, _, update = torch.sigmoid(x).split(d, -1)
        cand = torch.tanh(reset * x.split(d, -1)[1])
        return torch.lerp(h, cand, update)  # u * cand + (1 - u) * h

    def gru_bias(self) -> torch.Tensor:
        """The GRU norm's bias with the update gate's -1 (one sigmoid for both gates)."""
        return self.gru_norm.bias - self.update_shift

    def reset(
        self,
        prev: State,
        prev_action: torch.Tensor,
        is_first: torch.Tensor,
        init: State | None = None,
    ) -> tuple[State, torch.Tensor]:
        """Swap in the initial state and a zero action where ``is_first`` (B,) is set."""
        if not bool(is_first.any()):
            return prev, prev_action
        init = init if init is not None else self.initial(prev.h.shape[0])
        first = is_first[:, None]
        h = torch.where(first, init.h, prev.h)
        z = torch.where(first[..., None], init.z, prev.z)
        classes = None
        if prev.classes is not None:
            classes = torch.where(first, init.classes, prev.classes)
        return State(h, z, classes), prev_action * ~first

    def imagine_step(
        self, prev: State, action: torch.Tensor, sample: bool = True, generator=None
    ) -> State:
        """One prior step: (B,) state + (B, A) one-hot action -> next (B,) state."""
        h = self.recurrent(prev, action)
        z, classes = self._latent(self.img_logits(self.img_out(h)), sample, generator)
        return State(h, z, classes)

    def obs_step(
        self,
        prev: State,
        prev_action: torch.Tensor,
        embed: torch.Tensor,
        is_first: torch.Tensor,
        sample: bool = True,
        generator=None,
    ) -> tuple[State, torch.Tensor]:
        """One posterior step -> (state, (B, S, K) posterior log-probs)."""
        prev, prev_action = self.reset(prev, prev_action, is_first)
        h = self.recurrent(prev, prev_action)
        x = self.obs_logits(self.obs_norm(self.obs_h(h) + self.obs_e(embed)))
        z, classes = self._latent(x, sample, generator)
        return State(h, z, classes), self._logp(x)

    def observe(
        self,
        embed: torch.Tensor,
        prev_action: torch.Tensor,
        is_first: torch.Tensor,
        start: State | None = None,
        sample: bool = True,
        generator=None,
    ) -> tuple[State, torch.Tensor, torch.Tensor]:
        """Posterior over a sequence.

        embed (B, T, E), prev_action (B, T, A) one-hot, is_first (B, T) bool ->
        states with h (B, T, D), z (B, T, S, K); posterior and prior log-probs (B, T, S, K).
        """
        b, t = embed.shape[:2]
        init = self.initial(b)
        state = start if start is not None else init
        linear, norm, act = self.img_in
        sk = self.stoch * self.classes
        # what does not depend on the state, batched over time: the embed half of obs_out
        # and img_in's action columns (the action that led to an is_first frame is zero)
        e = self.obs_e(embed)  # (B, T, U)
        a = F.linear(prev_action * (~is_first)[..., None], linear.weight[:, sk:])  # (B, T, U)
        firsts = is_first.any(0).tolist()
        # the loop's weights are cast once (to the autocast dtype, if any) and each one's
        # gradient is one matmul for all steps (StepLinear)
        device = embed.device.type
        dtype = torch.get_autocast_dtype(device) if torch.is_autocast_enabled(device) else None
        with torch.autocast(device, enabled=False):
            e, a = e.to(dtype or e.dtype).unbind(1), a.to(dtype or a.dtype).unbind(1)
            z_in = StepLinear(linear.weight[:, :sk], dtype=dtype)
            gru = StepLinear(self.gru.weight, dtype=dtype)
            obs_h = StepLinear(self.obs_h.weight, dtype=dtype)
            logits = StepLinear(self.obs_logits.weight, self.obs_logits.bias, dtype=dtype)
            bias = self.gru_bias()
            offsets = torch.arange(0, sk, self.classes, device=embed.device)
            h, z, classes = state.h.float(), state.z.float(), state.z_indices
            hs, zs, cs, xs = [], [], [], []
            for i in range(t):
                if firsts[i]:
                    first = is_first[:, i, None]
                    h = torch.where(first, init.h.float(), h)
                    z = torch.where(first[..., None], init.z.float(), z)
                    classes = torch.where(first, init.classes, classes)
                x = act(norm(z_in(z, a[i], classes + offsets)))
                h = self._gru(gru(torch.cat([x, h], -1)), h, bias)
                x = logits(self.obs_norm(obs_h(h, e[i])))
                z, classes = self._latent(x, sample, generator)
                hs.append(h)
                zs.append(z)
                cs.append(classes)
                xs.append(x)
        h, z, classes = torch.stack(hs, 1), torch.stack(zs, 1), torch.stack(cs, 1)
        post = self._logp(torch.stack(xs, 1))  # (B, T, S, K): batched over time
        prior = self.prior_logp(h)  # (B, T, S, K): batched over time, after the loop
        return State(h, z, classes), post, prior

    def one_hot(self, action: torch.Tensor) -> torch.Tensor:
        """(...,) int actions -> (..., A) float one-hot."""
        return F.one_hot(action.long(), self.actions).float()
