"""Road layers drawn once per map in the world frame, then cropped per agent.

Both layers share one uint8 canvas as bit flags (1: drivable, 2: marking), so each agent's
crop is a single nearest-neighbour ``cv2.warpAffine``. Markings are painted as one-pixel
wide quads per segment (about two pixels once cv2 includes their outline): thin, and
never broken by a rotated nearest-neighbour crop, which a one-pixel cv2 line would be.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from callwm.bev.frame import BevFrame
from callwm.errors import UserError
from callwm.sim import polyline
from callwm.sim.world_state import RoadGeometry

DRIVABLE_BIT, MARKING_BIT = 1, 2
MARKING_PX = 1.0  # width of a lane marking's quads, in pixels
SHIFT = 4  # cv2 fixed-point bits: vertices placed to 1/16 px
MAX_CANVAS_PIXELS = 400_000_000  # 400 MB: a map beyond this needs a coarser BEV
DASH_M, GAP_M = 3.0, 6.0  # a broken lane line: 3 m painted, 6 m gap, fixed to the road


def to_fixed(uv: np.ndarray) -> np.ndarray:
    """Continuous pixel coordinates -> cv2 fixed-point vertices (pixel centres at +0.5)."""
    return np.round((uv - 0.5) * (1 << SHIFT)).astype(np.int32)


def line_px(ppm: float, metres: float) -> int:
    """A stroke of ``metres`` in whole pixels, at least one."""
    return max(1, round(metres * ppm))


def dashes(line: np.ndarray, dash: float = DASH_M, gap: float = GAP_M) -> list[np.ndarray]:
    """The painted pieces of a broken line along (P, 2) ``line``, each (Q, 2): ``dash``
    metres every ``dash + gap`` metres from its start, so they stay put as a car drives by
    and its BEV shows its own motion even with nothing else in sight."""
    cum = polyline.arc_length(line)
    out = []
    for start in np.arange(0.0, cum[-1], dash + gap):
        end = min(start + dash, cum[-1])
        inner = cum[(cum > start) & (cum < end)]
        out.append(polyline.interpolate(line, np.concatenate([[start], inner, [end]])))
    return out


def _segment_quads(line: np.ndarray, width: float) -> np.ndarray:
    """(S, 4, 2) rectangles ``width`` wide around the S non-empty segments of line (P, 2)."""
    a, b = line[:-1], line[1:]
    d = b - a
    length = np.hypot(d[:, 0], d[:, 1])
    keep = length > 0
    a, b, d, length = a[keep], b[keep], d[keep], length[keep]
    n = np.stack([-d[:, 1], d[:, 0]], axis=1) * (width / 2 / length)[:, None]
    return np.stack([a + n, b + n, b - n, a - n], axis=1)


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
        dashed = road.dashed or (False,) * len(road.markings)
        for line, broken in zip(road.markings, dashed, strict=True):
            for piece in dashes(line) if broken else [line]:
                for quad in _segment_quads(self.world_to_canvas(piece), MARKING_PX):
                    cv2.fillConvexPoly(markings, to_fixed(quad), 255, cv2.LINE_8, SHIFT)
        self.drivable, self.markings = drivable, markings  # (H, W) uint8 0/255
        self.flags = (drivable & DRIVABLE_BIT) | (markings & MARKING_BIT)  # (H, W) bit flags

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

    def crop(self, frame: BevFrame, pos: np.ndarray, yaw: np.ndarray) -> np.ndarray:
        """(A, S, S) bit flags of the road around agents at pos (A, 2) facing yaw (A,)."""
        out = np.empty((pos.shape[0], frame.size, frame.size), np.uint8)
        flags = cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP
        for a, mat in enumerate(self.crop_matrices(frame, pos, yaw)):
            cv2.warpAffine(self.flags, mat, (frame.size, frame.size), dst=out[a], flags=flags)
        return out
