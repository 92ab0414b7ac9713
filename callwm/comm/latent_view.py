"""Decoding received latents into vehicle layers with the shared world model's decoder."""

from __future__ import annotations

import numpy as np
import torch
from torch.nn import functional as F

from callwm.bev.frame import CHANNEL_INDEX, BevFrame
from callwm.comm.keyframes import Roll
from callwm.comm.link import LayerDecoder
from callwm.dreamer.protocol import WorldModelProtocol

# A sender's own box and the vehicles it sees; its "shared" channel is not relayed, so a
# vehicle never comes back to the receiver it came from through another sender.
VEHICLE_CHANNELS = ("ego", "seen")


def model_input(bev: np.ndarray, image: int) -> torch.Tensor:
    """(M, C, S, S) uint8 masks -> (M, C, image, image) uint8 masks, area-averaged."""
    x = torch.as_tensor(bev)
    if x.shape[-1] == image:
        return x
    small = F.interpolate(x.float(), size=(image, image), mode="area")
    return ((small >= 127.5) * 255).to(torch.uint8)


def layer_decoder(model: WorldModelProtocol, frame: BevFrame, batch: int = 256) -> LayerDecoder:
    """A ``LayerDecoder`` that runs ``model.decode`` batched and resizes to ``frame``."""
    channels = [CHANNEL_INDEX[c] for c in VEHICLE_CHANNELS]
    device = model.device

    @torch.no_grad()
    def decode(z: np.ndarray, h: np.ndarray) -> np.ndarray:
        out = []
        for start in range(0, len(z), batch):
            zt = torch.as_tensor(z[start : start + batch], device=device)
            ht = torch.as_tensor(h[start : start + batch], device=device, dtype=torch.float32)
            probs = torch.sigmoid(model.decode(zt, ht).float())[:, channels].amax(1)  # (M, s, s)
            if probs.shape[-1] != frame.size:
                probs = F.interpolate(
                    probs[:, None], size=(frame.size, frame.size), mode="bilinear"
                )[:, 0]
            out.append((probs * 255).round().to(torch.uint8).cpu().numpy())
        return np.concatenate(out) if out else np.zeros((0, frame.size, frame.size), np.uint8)

    return decode


def roll(model: WorldModelProtocol) -> Roll:
    """The shared world model's recurrent step, as a receiver runs it on a tracked state."""
    device = model.device

    @torch.no_grad()
    def step(h: np.ndarray, z: np.ndarray, action: np.ndarray) -> np.ndarray:
        ht = torch.as_tensor(h, device=device, dtype=torch.float32)
        zt = torch.as_tensor(z, device=device)
        at = torch.as_tensor(action, device=device)
        return model.recurrent(ht, zt, at).cpu().numpy()

    return step
