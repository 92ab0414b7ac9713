"""Road layers drawn once per map in the world frame, then cropped per agent.

Each agent's crop is one ``cv2.warpAffine`` per layer: nearest-neighbour for the
drivable area, bilinear plus a low threshold for the thin markings, so that a rotated
one-pixel line stays unbroken instead of dropping pixels as a nearest-neighbour crop would.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from callwm.bev.frame import BevFrame
from callwm.errors import UserError
from callwm.sim.world_state import RoadGeometry

MARKING_THRESHOLD = 64  # of 255, after bilinear resampling
MARKING_WIDTH = 0.3  # m: painted width of a lane marking
SHIFT = 4  # cv2 fixed-point bits: vertices placed to 1/16 px
_NEAREST = cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP
_LINEAR = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
MAX_CANVAS_PIXELS = 400_000_000  # 400 MB: a map beyond this needs a coarser BEV


def to_fixed(uv: np.ndarray) -> np.ndarray:
    """Continuous pixel coordinates -> cv2 fixed-point vertices (pixel centres at +0.5)."""
    return np.round((uv - 0.5) * (1 << SHIFT)).astype(np.int32)


def line_px(ppm: float, metres: float) -> int:
    """A stroke of ``metres`` in whole pixels, at least one."""
    return max(1, round(metres * ppm))


class RoadCanvas:
    def __init__(self, road: RoadGeometry, ppm: float, pad: float = 2.0):
        xmin, ymin, xmax, ymax = road.bounds
        self.ppm = ppm
        self.x0, self.y0 = xmin - pad, ymax + pad  # world point of the canvas's top-left
        width = math.ceil((xmax - xmin + 2 * pad) * ppm)
        height = math.ceil((ymax - ymin + 2 * pad) * ppm)
        if width * height > MAX_CANVAS_PIXELS:
            raise UserError(
                f"map '{road.name}' is {xmax - xmin:.0f} x {ymax - ymin:.0f} m, too large to "
                f"rasterise at {ppm:g} px/m; lower bev.size or raise bev.meters"
            )
        drivable = np.zeros((height, width), np.uint8)
        for poly in road.lane_polygons:  # one call each: fillPoly with a list is even-odd
            cv2.fillPoly(drivable, [to_fixed(self.world_to_canvas(poly))], 255, cv2.LINE_8, SHIFT)
        markings = np.zeros_like(drivable)
        lines = [to_fixed(self.world_to_canvas(m)) for m in road.markings]
        cv2.polylines(markings, lines, False, 255, line_px(ppm, MARKING_WIDTH), cv2.LINE_8, SHIFT)
        self.drivable, self.markings = drivable, markings  # (H, W) uint8 0/255

    def world_to_canvas(self, pts: np.ndarray) -> np.ndarray:
        """World metres (..., 2) -> continuous canvas pixels (u right, v down)."""
        u = (pts[..., 0] - self.x0) * self.ppm
        v = (self.y0 - pts[..., 1]) * self.ppm
        return np.stack([u, v], axis=-1)

    def crop_matrices(self, frame: BevFrame, pos: np.ndarray, yaw: np.ndarray) -> np.ndarray:
        """(A, 2, 3) affine maps from BEV pixel index to canvas pixel index, per agent.

        Built from three pixel centres pushed through the frame's own transforms, so the
        crop agrees with ``BevFrame`` by construction.
        """
        centres = np.array([[0.5, 0.5], [1.5, 0.5], [0.5, 1.5]])  # indices (0,0),(1,0),(0,1)
        ego = frame.pixel_to_ego(centres)[None]  # (1, 3, 2)
        src = self.world_to_canvas(frame.ego_to_world(ego, pos, yaw)) - 0.5  # (A, 3, 2)
        mats = np.empty((pos.shape[0], 2, 3))
        mats[:, :, 0] = src[:, 1] - src[:, 0]
        mats[:, :, 1] = src[:, 2] - src[:, 0]
        mats[:, :, 2] = src[:, 0]
        return mats

    def crop(
        self,
        frame: BevFrame,
        pos: np.ndarray,
        yaw: np.ndarray,
        drivable: np.ndarray,
        markings: np.ndarray,
    ) -> None:
        """Write the road around agents at pos (A, 2) facing yaw (A,) into (A, S, S) masks."""
        size = (frame.size, frame.size)
        for a, mat in enumerate(self.crop_matrices(frame, pos, yaw)):
            cv2.warpAffine(self.drivable, mat, size, dst=drivable[a], flags=_NEAREST)
            cv2.warpAffine(self.markings, mat, size, dst=markings[a], flags=_LINEAR)
            cv2.threshold(
                markings[a], MARKING_THRESHOLD - 1, 255, cv2.THRESH_BINARY, dst=markings[a]
            )
