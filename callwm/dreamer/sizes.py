"""DreamerV3 model size presets (Hafner et al. 2023, table "Model sizes").

The CALL paper uses L for all experiments (its table "Model Sizes": GRU 2048, CNN
multiplier 64, dense 768, 4 MLP layers, 77M parameters).
"""

from __future__ import annotations

from dataclasses import dataclass

from callwm.errors import UserError


@dataclass(frozen=True)
class Size:
    deter: int  # GRU recurrent units
    depth: int  # CNN multiplier (channels of the first conv stage)
    units: int  # dense hidden units
    layers: int  # MLP layers of every head
    stoch: int = 32  # categorical latents
    classes: int = 32  # classes per latent


SIZES: dict[str, Size] = {
    "XS": Size(deter=256, depth=24, units=256, layers=1),
    "S": Size(deter=512, depth=32, units=512, layers=2),
    "M": Size(deter=1024, depth=48, units=640, layers=3),
    "L": Size(deter=2048, depth=64, units=768, layers=4),
}


def get_size(name: str) -> Size:
    if name not in SIZES:
        raise UserError(f"unknown model size '{name}'; choose one of: {', '.join(SIZES)}")
    return SIZES[name]
