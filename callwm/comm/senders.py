"""The sending side's world-model state: every vehicle that may send runs the shared world model.

A vehicle's h is recurrent, so it must be filtered every step to be worth sending. Each
step the vehicles within reach of an agent (``link.within_reach``) are stepped
together in one batch on their own local BEVs; a vehicle that was not stepped the step
before starts from the initial state (``is_first``). Agents have a sender state too,
fed with their local (not fused) BEV: what a vehicle shares is what it saw itself.
"""

from __future__ import annotations

import numpy as np
import torch

from callwm.comm.latent_view import model_input
from callwm.dreamer.protocol import State, WorldModelProtocol


class SenderStates:
    def __init__(self, model: WorldModelProtocol) -> None:
        self.model = model
        self.reset()

    def reset(self) -> None:
        self._ids = np.zeros(0, np.int64)  # (K,) sorted ids stepped last step
        self._state: State | None = None

    @torch.no_grad()
    def step(
        self, ids: np.ndarray, bev: np.ndarray, prev_action: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """ids (S,), bev (S, C, H, W) uint8 local views, prev_action (S,) the actions that
        led to them (None: action 0).

        Returns z (S, G) int64 indices and h (S, D) float32, the posterior modes.
        """
        model = self.model
        device = model.device
        s = len(ids)
        prev = model.initial(s)
        known = np.zeros(s, bool)
        if self._state is not None and len(self._ids):
            at = np.clip(np.searchsorted(self._ids, ids), 0, len(self._ids) - 1)
            known = self._ids[at] == ids
            take = torch.as_tensor(at[known], device=device)
            keep = torch.as_tensor(known, device=device)
            h, z = prev.h.clone(), prev.z.clone()
            h[keep], z[keep] = self._state.h[take], self._state.z[take]
            prev = State(h, z)
        action = torch.zeros(s, dtype=torch.long, device=device)
        if prev_action is not None:
            action = torch.as_tensor(prev_action, dtype=torch.long, device=device)
        obs = model_input(bev, model.image).to(device)
        state = model.step(obs, prev, action, torch.as_tensor(~known, device=device), sample=False)
        order = np.argsort(ids)
        self._ids = np.asarray(ids)[order]
        self._state = state.index(torch.as_tensor(order, device=device))
        return state.z_indices.cpu().numpy(), state.h.float().cpu().numpy()
