"""The seam between the world model and the rest of callwm.

``comm``, ``marl``, ``bench`` and evaluation reach the world model and the agent only
through these two protocols, never through their parts (an RSSM, an encoder): another
world model plugs in by satisfying ``WorldModelProtocol``, another learner by satisfying
``AgentProtocol``; ``callwm.marl.runtime.make_trainer`` is the one place that builds them.

Shapes: B agents or vehicles, S latents of K classes each (the ``Latent`` of the model),
D the size of h, C x H x W the observation (uint8 0/255 masks), T a sequence, Tc a
context, F the future.

A latent state is ``State(h, z)``: h (B, D) float, the model's recurrent (deterministic)
state, and z (B, S, K) one-hot, its stochastic state. What a vehicle sends is h and the
class index of each latent, ``State.z_indices`` (B, S); ``Latent`` fixes their sizes, and
with them the message format (``callwm.comm.message.LatentFormat``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import torch


@dataclass(frozen=True)
class Latent:
    """The wire format of a latent state: what travels in a message."""

    stoch: int  # S: categorical latents in z
    classes: int  # K: classes per latent
    deter: int  # D: size of the recurrent state h


@dataclass
class State:
    """A batch of latent states."""

    h: torch.Tensor  # (B, D) float
    z: torch.Tensor  # (B, S, K) one-hot (straight-through in training)
    # (B, S) int64 z's classes where the model knows them (a layer then looks z up)
    classes: torch.Tensor | None = None

    @property
    def z_indices(self) -> torch.Tensor:
        """(B, S) int64 class index of each latent: what a vehicle sends."""
        return self.classes if self.classes is not None else self.z.argmax(-1)

    def feat(self) -> torch.Tensor:
        return torch.cat([self.h, self.z.flatten(-2)], -1)  # (B, D + S*K)

    def detach(self) -> State:
        return State(self.h.detach(), self.z.detach(), self.classes)

    def index(self, idx) -> State:
        classes = self.classes[idx] if self.classes is not None else None
        return State(self.h[idx], self.z[idx], classes)


@runtime_checkable
class WorldModelProtocol(Protocol):
    """What the rest of callwm needs from a world model (``callwm.dreamer.world_model``)."""

    latent: Latent  # the sizes of z and h: the message format
    channels: int  # C of the observations it filters and decodes
    image: int  # H = W of the observations (the BEV is resized to this)
    actions: int  # A: size of the discrete action table

    @property
    def device(self) -> torch.device:
        """Where its tensors live: inputs go there."""
        ...

    def initial(self, batch: int) -> State:
        """(B,) initial states: where a vehicle's filtering starts."""
        ...

    def step(
        self,
        obs: torch.Tensor,
        prev_state: State,
        prev_action: torch.Tensor,
        is_first: torch.Tensor,
        sample: bool = True,
        generator: torch.Generator | None = None,
    ) -> State:
        """One filter step: obs (B, C, H, W) uint8, prev_action (B,) int (the action that
        led to obs), is_first (B,) bool (restart from ``initial``) -> the posterior (B,)."""
        ...

    def prior_logp(self, h: torch.Tensor) -> torch.Tensor:
        """The prediction of z before its observation: h (B, D) -> (B, S, K) log-probs."""
        ...

    def posterior_logp(self, obs: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
        """obs (B, C, H, W) uint8 seen with h (B, D) -> (B, S, K) posterior log-probs."""
        ...

    def recurrent(self, h: torch.Tensor, z: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """The deterministic part of a step, as a receiver rolls a sender's h forward:
        h (B, D), z (B, S) int indices, action (B,) int -> the next h (B, D)."""
        ...

    def decode(self, z: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
        """z (..., S) int indices or (..., S, K) one-hot, h (..., D) -> (..., C, H, W)
        logits of the masks (``torch.sigmoid`` gives their probabilities)."""
        ...

    def open_loop(
        self,
        obs: torch.Tensor,
        prev_action: torch.Tensor,
        is_first: torch.Tensor,
        future_action: torch.Tensor,
        sample: bool = False,
        generator: torch.Generator | None = None,
    ) -> dict[str, torch.Tensor]:
        """Filter a context, then predict F steps ahead under given actions.

        obs (B, Tc, C, H, W) uint8, prev_action (B, Tc) int, is_first (B, Tc) bool;
        future_action (B, F) int: future_action[:, k] leads into predicted frame k.
        Returns ``image`` (B, F, C, H, W) mask probabilities, ``z`` (B, F, S) int, ``h``
        (B, F, D) and the last context posterior ``context_z`` (B, S), ``context_h`` (B, D).
        """
        ...

    def filter_frames(
        self, obs: torch.Tensor, prev_action: torch.Tensor, is_first: torch.Tensor
    ) -> dict[str, torch.Tensor]:
        """Filter real frames without sampling: obs (B, T, C, H, W) uint8, prev_action
        (B, T) int, is_first (B, T) bool -> ``z`` (B, T, S) the posterior's mode after each
        frame and ``one_step`` (B, T, C, H, W) each frame's mask probabilities predicted
        from the frames before it."""
        ...


@runtime_checkable
class AgentProtocol(Protocol):
    """What the training loop, its workers and evaluation need from the learning agent
    (``callwm.dreamer.trainer.Trainer``): one agent acts for all N agents, batched."""

    wm: WorldModelProtocol
    device: torch.device
    updates: int  # learner updates done so far

    def policy_step(
        self,
        obs: torch.Tensor | Any,
        state: State | None,
        prev_action: torch.Tensor | Any,
        is_first: torch.Tensor | Any,
        sample: bool = True,
    ) -> tuple[torch.Tensor, State]:
        """obs (N, C, H, W) uint8, state (N,) or None (all start), prev_action (N,) int,
        is_first (N,) bool -> actions (N,) int (a sample, or the mode) and the posteriors."""
        ...

    def update(self, batch: Mapping[str, Any], behavior: bool = True) -> dict[str, float]:
        """One learning step on a replay batch of (B, T) slices (``callwm.dreamer.replay``);
        ``behavior`` False: the world model only. Returns scalar metrics."""
        ...

    def weights(self) -> dict[str, dict[str, torch.Tensor]]:
        """What acting needs (a rollout worker's copy), as CPU tensors."""
        ...

    def load_weights(self, weights: dict[str, dict[str, torch.Tensor]]) -> None:
        """Take ``weights()`` of another agent of the same architecture."""
        ...

    def save(self, path: str | Path) -> Path:
        """Everything learning needs to go on (weights, optimisers, generators), atomically."""
        ...

    def load(self, path: str | Path) -> None:
        """Restore ``save``; a file of another architecture is a ``UserError``."""
        ...
