"""RGB images of BEV rasters for people, in the paper's palette (the ``ego_speed`` gauge is a
number, not a place: it is not painted)."""

from __future__ import annotations

import numpy as np

from callwm.bev.frame import CHANNEL_INDEX

# RGB colours, painted in this order (later layers cover earlier ones).
PALETTE: dict[str, tuple[int, int, int]] = {
    "background": (0, 0, 0),
    "drivable": (50, 50, 50),
    "markings": (200, 200, 200),
    "intentions": (255, 255, 0),  # others' waypoints: yellow
    "ego_route": (0, 90, 255),  # ego waypoints: blue
    "unobserved": (128, 128, 128),  # debug view only: vehicles the agent does not know
    "shared": (255, 255, 0),  # known via sharing: yellow
    "seen": (0, 220, 0),  # directly observed: green
    "ego": (255, 0, 0),  # ego: red
}


def to_rgb(rasters: np.ndarray, unobserved: np.ndarray | None = None) -> np.ndarray:
    """rasters (..., C, S, S) uint8 masks -> (..., S, S, 3) uint8 RGB.

    unobserved (..., S, S): optional mask of vehicles the agent does not know, drawn gray.
    """
    out = np.empty((*rasters.shape[:-3], *rasters.shape[-2:], 3), np.uint8)
    out[...] = PALETTE["background"]
    for name, colour in PALETTE.items():
        if name == "background":
            continue
        if name == "unobserved":
            mask = unobserved
        else:
            mask = rasters[..., CHANNEL_INDEX[name], :, :]
        if mask is not None:
            out[mask > 0] = colour
    return out
