"""The DreamerV3 agent: world model + actor-critic, their optimisers, checkpoints.

One ``Trainer`` serves all agents (the paper's homogeneous case): its world model and
policy run batched over every agent at once.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from callwm.config import ModelConfig
from callwm.dreamer import checkpoint
from callwm.dreamer.behavior import Behavior
from callwm.dreamer.data_parallel import DataParallel
from callwm.dreamer.nets import onehot_lookup
from callwm.dreamer.phases import phase
from callwm.dreamer.protocol import State
from callwm.dreamer.sizes import get_size
from callwm.dreamer.world_model import WorldModel
from callwm.errors import UserError
from callwm.host import resolve_precision


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        device = torch.device(name)
    except RuntimeError:
        raise UserError(f"model.device '{name}' is not a torch device (auto, cpu, cuda)") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise UserError(f"model.device is '{name}' but torch sees no CUDA device; use auto")
    return device


def _adam(params, lr: float, eps: float, device: torch.device) -> torch.optim.Adam:
    # fused Adam: one kernel for all parameters (CPU and CUDA since torch 2.4)
    return torch.optim.Adam(params, lr=lr, eps=eps, fused=device.type in ("cpu", "cuda"))


class Trainer:
    """The DreamerV3 agent; satisfies ``callwm.dreamer.protocol.AgentProtocol``.

    ``channels`` and ``actions`` are the observation's C and the action table's size;
    everything else comes from ``cfg``. ``world_model`` builds the world model (a
    ``WorldModel`` subclass, say) from the same keywords as ``WorldModel``.
    """

    def __init__(
        self,
        cfg: ModelConfig,
        *,
        channels: int,
        actions: int,
        seed: int = 0,
        pos_weight: Sequence[float] | None = None,  # (C,) see WorldModel
        world_model: Callable[..., WorldModel] = WorldModel,
    ):
        self.cfg = cfg
        self.device = resolve_device(cfg.device)
        if cfg.threads > 0:
            torch.set_num_threads(cfg.threads)
        size = get_size(cfg.size)
        self.arch = {
            "size": cfg.size,
            "image": cfg.image,
            "channels": channels,
            "actions": actions,
        }
        torch.manual_seed(seed)
        self.wm = world_model(
            size=size,
            channels=channels,
            image=cfg.image,
            actions=actions,
            cfg=cfg,
            pos_weight=pos_weight,
        ).to(self.device, memory_format=torch.channels_last)
        self.behavior = Behavior(self.wm, units=size.units, layers=size.layers, cfg=cfg).to(
            self.device
        )
        self.wm_opt = _adam(self.wm.parameters(), cfg.wm_lr, cfg.wm_eps, self.device)
        self.actor_opt = _adam(
            self.behavior.actor.parameters(), cfg.actor_lr, cfg.ac_eps, self.device
        )
        self.critic_opt = _adam(
            self.behavior.critic.parameters(), cfg.critic_lr, cfg.ac_eps, self.device
        )
        self.seed = seed
        self.generator = torch.Generator(self.device).manual_seed(seed)
        self.data_parallel: DataParallel | None = None  # see join
        self.updates = 0
        self.precision = resolve_precision(cfg.precision, self.device.type)
        self.bf16 = self.precision == "bf16"

    def join(self, data_parallel: DataParallel) -> None:
        """Update as one rank of ``data_parallel``: gradients and the return percentiles
        over all ranks. Rank 0 keeps its noise generator (the one checkpoints hold); the
        others draw their own, so no two shares of a batch see the same noise."""
        self.data_parallel = data_parallel
        self.behavior.retnorm.gather = data_parallel.gather
        self.reseed()

    def reseed(self) -> None:
        """A rank's own noise generator, from the seed, the rank and the update count."""
        rank = self.data_parallel.rank if self.data_parallel is not None else 0
        if rank > 0:
            self.generator.manual_seed(hash((self.seed, rank, self.updates)) % 2**63)

    def _average(self, *nets: torch.nn.Module) -> None:
        if self.data_parallel is not None:
            self.data_parallel.average_gradients(p for net in nets for p in net.parameters())

    # ------------------------------------------------------------------ helpers

    def _autocast(self):
        if not self.bf16:
            return contextlib.nullcontext()
        return torch.autocast(self.device.type, dtype=torch.bfloat16)

    def to_tensors(self, batch: dict[str, Any]) -> dict[str, torch.Tensor]:
        return {k: torch.as_tensor(np.asarray(v)).to(self.device) for k, v in batch.items()}

    # ------------------------------------------------------------------ training

    def update(self, batch: dict[str, Any], behavior: bool = True) -> dict[str, float]:
        """One world-model and (unless ``behavior`` is False, e.g. while pretraining the
        model on prefilled data) one actor-critic update on a replay batch of (B, T)
        slices (see ``world_model`` for the fields)."""
        data = self.to_tensors(batch)
        with phase("wm_forward"), self._autocast(), onehot_lookup():
            wm_loss, post, metrics = self.wm.loss(data, self.generator)
        with phase("wm_backward"):
            self.wm_opt.zero_grad(set_to_none=True)
            wm_loss.backward()
        with phase("optimiser"):
            self._average(self.wm)
            norm = torch.nn.utils.clip_grad_norm_(
                self.wm.parameters(), self.cfg.wm_clip, foreach=True
            )
            metrics["wm/grad_norm"] = float(norm)
            self.wm_opt.step()
        if not behavior:
            self.updates += 1
            return metrics

        post = post.detach()
        start = State(post.h.flatten(0, 1), post.z.flatten(0, 1), post.classes.flatten(0, 1))
        start_cont = 1.0 - data["is_terminal"].flatten().float()
        with self._autocast(), onehot_lookup():
            actor_loss, critic_loss, ac = self.behavior.loss(
                self.wm, start, start_cont, self.generator
            )
        with phase("ac_backward"):
            self.actor_opt.zero_grad(set_to_none=True)
            self.critic_opt.zero_grad(set_to_none=True)
            (actor_loss + critic_loss).backward()  # disjoint parameters: one backward
        with phase("optimiser"):
            self._average(self.behavior.actor, self.behavior.critic)
            for opt, net in (
                (self.actor_opt, self.behavior.actor),
                (self.critic_opt, self.behavior.critic),
            ):
                torch.nn.utils.clip_grad_norm_(net.parameters(), self.cfg.ac_clip, foreach=True)
                opt.step()
            self.behavior.update_slow_critic()
        self.updates += 1
        metrics.update(ac)
        return metrics

    # ------------------------------------------------------------------ acting

    @torch.inference_mode()
    def policy_step(
        self,
        obs: torch.Tensor | np.ndarray,
        state: State | None,
        prev_action: torch.Tensor | np.ndarray,
        is_first: torch.Tensor | np.ndarray,
        sample: bool = True,
    ) -> tuple[torch.Tensor, State]:
        """One batched step for N agents: obs (N, C, H, W) uint8, prev_action (N,) int,
        is_first (N,) bool -> actions (N,) int and the new posterior state."""
        obs = torch.as_tensor(obs, device=self.device)
        prev_action = torch.as_tensor(prev_action, device=self.device)
        is_first = torch.as_tensor(is_first, device=self.device).bool()
        if state is None:
            state = self.wm.initial(obs.shape[0])
            is_first = torch.ones_like(is_first)
        with self._autocast():
            state = self.wm.step(obs, state, prev_action, is_first, sample, self.generator)
            action = self.behavior.act(state, sample, self.generator)
        return action, State(state.h.float(), state.z.float())

    # ------------------------------------------------------------------ workers

    def weights(self) -> dict[str, dict[str, torch.Tensor]]:
        """What acting needs: the world model and the actor, on the CPU (for a CPU learner
        these are its live tensors: serialise them, as ``ray.put`` does, before it updates)."""
        nets = {"wm": self.wm, "actor": self.behavior.actor}
        return {
            k: {n: t.detach().cpu() for n, t in m.state_dict().items()} for k, m in nets.items()
        }

    def load_weights(self, weights: dict[str, dict[str, torch.Tensor]]) -> None:
        self.wm.load_state_dict(weights["wm"])
        self.behavior.actor.load_state_dict(weights["actor"])

    # ------------------------------------------------------------------ checkpoints

    def state_dict(self) -> dict[str, Any]:
        return {
            "arch": self.arch,
            "wm": self.wm.state_dict(),
            "behavior": self.behavior.state_dict(),
            "wm_opt": self.wm_opt.state_dict(),
            "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
            "generator": self.generator.get_state(),
            "updates": self.updates,
        }

    def load_state_dict(self, data: dict[str, Any]) -> None:
        self.wm.load_state_dict(data["wm"])
        self.behavior.load_state_dict(data["behavior"])
        self.wm_opt.load_state_dict(data["wm_opt"])
        self.actor_opt.load_state_dict(data["actor_opt"])
        self.critic_opt.load_state_dict(data["critic_opt"])
        self.generator.set_state(data["generator"])
        self.updates = int(data["updates"])

    def save(self, path: str | Path) -> Path:
        return checkpoint.save(path, self.state_dict())

    def load(self, path: str | Path) -> None:
        self.load_state_dict(checkpoint.load(path, self.arch))
