"""Actor-critic learned in imagination (DreamerV3, 2023).

Imagined trajectories start from every posterior state of a training batch. The world
model is frozen and no gradient flows through sampled discrete actions: the actor learns
by REINFORCE on percentile-normalised advantages of lambda-returns, plus an entropy
bonus; the critic regresses the returns with two-hot targets and is pulled towards its
own EMA copy.
"""

from __future__ import annotations

import copy
from collections.abc import Callable

import torch
from torch import nn

from callwm.config import ModelConfig
from callwm.dreamer.dists import TwoHot, sample_onehot, sample_unimix, unimix_logits
from callwm.dreamer.nets import MLP
from callwm.dreamer.phases import phase
from callwm.dreamer.protocol import State
from callwm.dreamer.world_model import WorldModel


def lambda_return(
    reward: torch.Tensor, value: torch.Tensor, disc: torch.Tensor, lam: float
) -> torch.Tensor:
    """TD(lambda) returns of an imagined trajectory.

    reward (H, N): reward of the step t -> t+1; disc (H, N): gamma * cont of state t+1;
    value (H+1, N): critic at states 0..H. R_H = V_H and
    R_t = r_t + disc_t * ((1 - lam) * V_{t+1} + lam * R_{t+1}); returns R_0..R_{H-1}.
    """
    ret = [value[-1]]
    for t in reversed(range(reward.shape[0])):
        ret.append(reward[t] + disc[t] * ((1.0 - lam) * value[t + 1] + lam * ret[-1]))
    return torch.stack(ret[:0:-1])  # (H, N)


class ReturnNorm(nn.Module):
    """EMA of the 5th and 95th return percentiles; the scale is floored at ``limit``."""

    def __init__(self, decay: float, limit: float, lo: float = 0.05, hi: float = 0.95):
        super().__init__()
        self.decay, self.limit, self.lo, self.hi = decay, limit, lo, hi
        self.register_buffer("low", torch.zeros(()))
        self.register_buffer("high", torch.zeros(()))
        # a data-parallel update's (callwm.dreamer.data_parallel): every rank's returns
        self.gather: Callable[[torch.Tensor], torch.Tensor] | None = None

    @torch.no_grad()
    def forward(self, ret: torch.Tensor) -> torch.Tensor:
        """Update with (H, N) returns; return the scale max(limit, P95 - P5)."""
        ret = ret.float().flatten()
        if self.gather is not None:
            ret = self.gather(ret)
        q = torch.quantile(ret, torch.tensor([self.lo, self.hi], device=ret.device))
        self.low.mul_(self.decay).add_((1 - self.decay) * q[0])
        self.high.mul_(self.decay).add_((1 - self.decay) * q[1])
        return torch.clamp(self.high - self.low, min=self.limit)


class Actor(nn.Module):
    """Discrete policy: (N,) states (or their features (N, F)) -> (N, A) unimix
    log-probabilities."""

    def __init__(self, feat: int, actions: int, units: int, layers: int, unimix: float):
        super().__init__()
        self.net = MLP(feat, actions, units, layers)
        self.unimix = unimix

    def forward(self, state: State | torch.Tensor) -> torch.Tensor:
        return unimix_logits(self.net(state), self.unimix)


class Behavior(nn.Module):
    """The actor and critic on the features of ``wm``: MLPs of ``units`` x ``layers``; the
    imagination and return settings come from ``cfg`` (default: ``ModelConfig()``)."""

    def __init__(self, wm: WorldModel, *, units: int, layers: int, cfg: ModelConfig | None = None):
        super().__init__()
        cfg = cfg if cfg is not None else ModelConfig()
        feat = wm.rssm.feat_dim
        self.actor = Actor(feat, wm.actions, units, layers, cfg.unimix)
        self.critic = MLP(feat, 255, units, layers, zero_out=True)
        self.slow_critic = copy.deepcopy(self.critic).requires_grad_(False)
        self.retnorm = ReturnNorm(cfg.retnorm_decay, cfg.retnorm_limit)
        self.horizon, self.lam = cfg.horizon, cfg.return_lambda
        self.gamma = 1.0 - 1.0 / cfg.discount_horizon
        self.entropy, self.critic_ema, self.critic_reg = cfg.entropy, cfg.critic_ema, cfg.critic_reg
        self.twohot = TwoHot(255)

    def imagine(
        self, wm: WorldModel, start: State, generator: torch.Generator | None = None
    ) -> tuple[State, torch.Tensor, torch.Tensor]:
        """Roll the actor out in the frozen model for ``horizon`` steps from (N,) starts.

        Returns the trajectory (h (H+1, N, D), z (H+1, N, S, K)), the actions taken at
        states 0..H-1 as one-hot (H, N, A), and their log-probs with gradient (H, N, A).
        """
        state = start.detach()
        hs, cs, actions = [state.h], [state.z_indices], []
        # the loop records nothing for autograd (the actor's gradient: batched over the
        # trajectory below); its results are stacked outside, as tensors autograd may use
        with torch.inference_mode():
            for _ in range(self.horizon):
                action, _ = sample_unimix(self.actor.net(state), self.actor.unimix, generator)
                state = wm.rssm.imagine_step(state, action, True, generator)
                hs.append(state.h)
                cs.append(state.classes)
                actions.append(action)
        with torch.no_grad():
            classes = torch.stack(cs)  # (H+1, N, S)
            # the trajectory's one-hots from their classes (each step's is freed for the next)
            z = state.z.new_zeros(*classes.shape, state.z.shape[-1])
            z.scatter_(-1, classes.unsqueeze(-1), 1.0)
            h = torch.stack(hs)
        traj = State(h, z, classes)
        logp = self.actor(traj.index(slice(None, -1)))  # (H, N, A), grad into the actor only
        with torch.no_grad():
            actions = torch.stack(actions)
        return traj, actions, logp

    def loss(
        self,
        wm: WorldModel,
        start: State,
        start_cont: torch.Tensor,
        generator: torch.Generator | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor, dict[str, float]]:
        """start: (N,) posterior states, start_cont (N,) 1 - is_terminal ->
        (actor loss, critic loss, metrics)."""
        with phase("imagination"):
            traj, action, logp = self.imagine(wm, start, generator)
        after = traj.index(slice(1, None))  # states 1..H, no gradient
        with phase("ac_heads"), torch.no_grad():
            reward = wm.twohot.mean(wm.reward(after))  # (H, N)
            cont = (wm.cont(after).squeeze(-1) > 0).float()  # mode of the Bernoulli
            cont = torch.cat([start_cont[None].float(), cont])  # (H+1, N)
            weight = torch.cumprod(self.gamma * cont, 0) / self.gamma  # (H+1, N)
        with phase("ac_losses"):
            return self._losses(traj, action, logp, reward, cont, weight)

    def _losses(
        self,
        traj: State,  # (H+1, N) imagined states
        action: torch.Tensor,  # (H, N, A) one-hot actions taken
        logp: torch.Tensor,  # (H, N, A) their log-probs, with gradient
        reward: torch.Tensor,  # (H, N)
        cont: torch.Tensor,  # (H+1, N)
        weight: torch.Tensor,  # (H+1, N) discounted continuation weights
    ) -> tuple[torch.Tensor, torch.Tensor, dict[str, float]]:
        """The actor and critic losses of an imagined trajectory (see ``loss``)."""
        critic_logits = self.critic(traj)  # (H+1, N, 255)
        value = self.twohot.mean(critic_logits.detach())  # (H+1, N)
        ret = lambda_return(reward, value, self.gamma * cont[1:], self.lam)  # (H, N)
        scale = self.retnorm(ret)
        adv = (ret - value[:-1]) / scale  # (H, N)
        logpi = (logp * action).sum(-1)  # (H, N): log-prob of the sampled action
        ent = -(logp.exp() * logp).sum(-1)
        w = weight[:-1]
        actor_loss = (w * -(logpi * adv + self.entropy * ent)).mean()
        with torch.no_grad():
            slow = self.twohot.mean(self.slow_critic(traj.index(slice(None, -1))))
        # the returns' and the slow critic's log-likelihoods, through one log-softmax
        code = self.twohot.encode(ret) + self.critic_reg * self.twohot.encode(slow)
        critic_loss = (w * -self.twohot.log_likelihood(critic_logits[:-1], code)).mean()
        metrics = {
            "ac/actor_loss": actor_loss.item(),
            "ac/critic_loss": critic_loss.item(),
            "ac/return": ret.mean().item(),
            "ac/reward": reward.mean().item(),
            "ac/entropy": ent.mean().item(),
            "ac/scale": float(scale),
        }
        return actor_loss, critic_loss, metrics

    @torch.no_grad()
    def update_slow_critic(self) -> None:
        mix = 1.0 - self.critic_ema
        for slow, fast in zip(self.slow_critic.parameters(), self.critic.parameters(), strict=True):
            slow.lerp_(fast, mix)

    def act(
        self, state: State, sample: bool = True, generator: torch.Generator | None = None
    ) -> torch.Tensor:
        """(N,) states -> (N,) int actions (a sample, or the mode)."""
        logp = self.actor(state)
        if sample:
            return sample_onehot(logp, generator).argmax(-1)
        return logp.argmax(-1)
