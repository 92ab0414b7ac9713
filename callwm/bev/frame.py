"""The ego-centric BEV frame and the channel layout shared by ``bev`` and ``comm``.

Ego frame: origin at the ego's box centre, x forward, y to the left (metres).
Pixel frame (heading up): continuous coordinates (u, v) = (column, row); pixel (r, c)
covers u in [c, c+1) and v in [r, r+1). The ego sits on the vertical centre line,
``ego_offset`` metres above the bottom edge; forward is up (decreasing v), left is
decreasing u.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from callwm.config import BevConfig

# Mask channels of a BEV raster, in this order (uint8, 0 or 255).
CHANNELS: tuple[str, ...] = (
    "drivable",  # drivable area
    "markings",  # lane markings
    "ego_route",  # the ego's planned waypoints
    "ego",  # the ego vehicle
    "ego_speed",  # a gauge of the ego's speed: the filled share of the channel is v / v_max
    "seen",  # vehicles the ego sees directly
    "shared",  # vehicles known only through sharing
    "intentions",  # other vehicles' planned waypoints
)
CHANNEL_INDEX: dict[str, int] = {name: i for i, name in enumerate(CHANNELS)}
# the vehicle channels: the occupancy that prediction accuracy scores and
# model.vehicle_weight weights
OCCUPANCY_CHANNELS: tuple[int, ...] = (CHANNEL_INDEX["seen"], CHANNEL_INDEX["shared"])


@dataclass(frozen=True)
class BevFrame:
    size: int = 128  # pixels per side
    meters: float = 32.0  # metres across
    ego_offset: float = 12.0  # metres from the bottom edge to the ego

    @classmethod
    def from_config(cls, cfg: BevConfig) -> BevFrame:
        """The frame of the ``bev`` section: every agent's and every sender's BEV."""
        return cls(size=cfg.size, meters=cfg.meters, ego_offset=cfg.ego_offset)

    @property
    def ppm(self) -> float:
        """Pixels per metre."""
        return self.size / self.meters

    def world_to_ego(self, pts: np.ndarray, ego_pos: np.ndarray, ego_yaw: np.ndarray) -> np.ndarray:
        """World points into each ego's frame.

        pts (..., P, 2) or broadcastable against ego_pos (..., 2) and ego_yaw (...,).
        Returns (..., P, 2) as (forward, left).
        """
        c, s = np.cos(ego_yaw)[..., None], np.sin(ego_yaw)[..., None]
        d = pts - ego_pos[..., None, :]
        fwd = c * d[..., 0] + s * d[..., 1]
        left = -s * d[..., 0] + c * d[..., 1]
        return np.stack([fwd, left], axis=-1)

    def ego_to_world(self, pts: np.ndarray, ego_pos: np.ndarray, ego_yaw: np.ndarray) -> np.ndarray:
        """Inverse of ``world_to_ego``."""
        c, s = np.cos(ego_yaw)[..., None], np.sin(ego_yaw)[..., None]
        x = c * pts[..., 0] - s * pts[..., 1]
        y = s * pts[..., 0] + c * pts[..., 1]
        return np.stack([x, y], axis=-1) + ego_pos[..., None, :]

    def ego_to_pixel(self, pts: np.ndarray) -> np.ndarray:
        """Ego-frame (forward, left) metres -> continuous (u, v) pixel coordinates."""
        u = self.size / 2 - pts[..., 1] * self.ppm
        v = self.size - (self.ego_offset + pts[..., 0]) * self.ppm
        return np.stack([u, v], axis=-1)

    def pixel_to_ego(self, uv: np.ndarray) -> np.ndarray:
        """Inverse of ``ego_to_pixel``."""
        left = (self.size / 2 - uv[..., 0]) / self.ppm
        fwd = (self.size - uv[..., 1]) / self.ppm - self.ego_offset
        return np.stack([fwd, left], axis=-1)

    def world_to_pixel(
        self, pts: np.ndarray, ego_pos: np.ndarray, ego_yaw: np.ndarray
    ) -> np.ndarray:
        return self.ego_to_pixel(self.world_to_ego(pts, ego_pos, ego_yaw))
