"""Network building blocks: LayerNorm+SiLU dense and conv stacks, the image codec.

Every hidden layer is Linear/Conv (no bias) -> LayerNorm -> SiLU, as in DreamerV3.
Convolutions normalise over channels only (LayerNorm at each pixel).
"""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn import functional as F

from callwm.errors import UserError

MIN_RES = 4  # the encoder halves the image until it is 4x4


def init_weights(module: nn.Module) -> None:
    """Truncated normal with fan-average variance, zero biases (DreamerV3's init)."""
    for m in module.modules():
        if isinstance(m, nn.Linear | nn.Conv2d | nn.ConvTranspose2d):
            w = m.weight
            if isinstance(m, nn.Linear):
                fan_in, fan_out = w.shape[1], w.shape[0]
            else:
                space = w[0, 0].numel()
                fan_in, fan_out = w.shape[1] * space, w.shape[0] * space
                if isinstance(m, nn.ConvTranspose2d):
                    fan_in, fan_out = fan_out, fan_in
            std = math.sqrt(1.0 / ((fan_in + fan_out) / 2)) / 0.87962566103423978
            nn.init.trunc_normal_(w, 0.0, std, -2.0 * std, 2.0 * std)
            if m.bias is not None:
                nn.init.zeros_(m.bias)


def zero_init(layer: nn.Linear) -> nn.Linear:
    nn.init.zeros_(layer.weight)
    nn.init.zeros_(layer.bias)
    return layer


class ChannelNorm(nn.Module):
    """LayerNorm over the channels of a (B, C, H, W) map, separately at each pixel."""

    def __init__(self, channels: int, eps: float = 1e-3):
        super().__init__()
        self.norm = nn.LayerNorm(channels, eps=eps)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.norm(x.permute(0, 2, 3, 1)).permute(0, 3, 1, 2)


def dense(inp: int, out: int) -> nn.Sequential:
    """Linear -> LayerNorm -> SiLU."""
    return nn.Sequential(nn.Linear(inp, out, bias=False), nn.LayerNorm(out, eps=1e-3), nn.SiLU())


class MLP(nn.Module):
    """``layers`` dense blocks then a linear output (zero-initialised if ``zero_out``)."""

    def __init__(self, inp: int, out: int, units: int, layers: int, zero_out: bool = False):
        super().__init__()
        blocks = [dense(inp if i == 0 else units, units) for i in range(layers)]
        self.body = nn.Sequential(*blocks)
        init_weights(self)
        self.out = nn.Linear(units if layers else inp, out)
        if zero_out:
            zero_init(self.out)
        else:
            init_weights(self.out)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.out(self.body(x))


def stages(image: int) -> int:
    """Number of stride-2 stages from ``image`` pixels down to 4x4."""
    n = int(round(math.log2(image / MIN_RES)))
    if image < 2 * MIN_RES or MIN_RES * 2**n != image:
        raise UserError(f"model.image must be a power of two >= 8 (16, 32, 64, 128), got {image}")
    return n


class Encoder(nn.Module):
    """(N, C, H, W) uint8 masks -> (N, E) embedding; depth doubles at each stride-2 conv."""

    def __init__(self, channels: int, image: int, depth: int):
        super().__init__()
        layers: list[nn.Module] = []
        inp, out = channels, depth
        for _ in range(stages(image)):
            layers += [nn.Conv2d(inp, out, 4, 2, 1, bias=False), ChannelNorm(out), nn.SiLU()]
            inp, out = out, out * 2
        self.net = nn.Sequential(*layers)
        self.out_dim = inp * MIN_RES * MIN_RES
        init_weights(self)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        x = obs.to(self.net[0].weight.dtype) / 255.0 - 0.5  # (N, C, H, W) in [-0.5, 0.5]
        return self.net(x).flatten(1)  # (N, E)


class Decoder(nn.Module):
    """(N, F) model features -> (N, C, H, W) per-pixel Bernoulli logits of the masks."""

    def __init__(self, feat: int, channels: int, image: int, depth: int):
        super().__init__()
        n = stages(image)
        self.top = depth * 2 ** (n - 1)
        self.inp = nn.Linear(feat, self.top * MIN_RES * MIN_RES)
        layers: list[nn.Module] = []
        ch = self.top
        for _ in range(n - 1):
            layers += [
                nn.ConvTranspose2d(ch, ch // 2, 4, 2, 1, bias=False),
                ChannelNorm(ch // 2),
                nn.SiLU(),
            ]
            ch //= 2
        layers.append(nn.ConvTranspose2d(ch, channels, 4, 2, 1))
        self.net = nn.Sequential(*layers)
        init_weights(self)

    def forward(self, feat: torch.Tensor) -> torch.Tensor:
        x = self.inp(feat).view(-1, self.top, MIN_RES, MIN_RES)
        return self.net(x.contiguous(memory_format=torch.channels_last))  # (N, C, H, W) logits


def bce_sum(
    logits: torch.Tensor, target: torch.Tensor, pos_weight: torch.Tensor | None = None
) -> torch.Tensor:
    """(N, C, H, W) logits, uint8 0/255 targets -> (N,) summed per-pixel BCE.

    ``pos_weight`` (C, 1, 1) scales the loss of occupied pixels per channel (1: the exact
    likelihood)."""
    logits = logits.float()
    y = torch.empty_like(logits)  # same memory layout as the logits: a fast elementwise op
    y.copy_(target > 127)
    loss = F.binary_cross_entropy_with_logits(logits, y, reduction="none", pos_weight=pos_weight)
    return loss.sum((1, 2, 3))
