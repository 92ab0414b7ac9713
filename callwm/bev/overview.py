"""A top-down picture of the world for people: road, vehicles, agents' communication ranges.

Vehicles take the palette's colours from the agents' point of view: agents red, vehicles
some agent sees green, vehicles known to some agent only through sharing yellow, the rest
gray. Each agent's communication range is a circle labelled with the agent's vehicle id.
"""

from __future__ import annotations

import cv2
import numpy as np

from callwm.bev.boxes import box_corners
from callwm.bev.observer import BevBatch
from callwm.bev.rgb import PALETTE
from callwm.bev.road import SHIFT, RoadCanvas, to_fixed
from callwm.sim.world_state import WorldState


def overview(
    state: WorldState,
    batch: BevBatch,
    ranges: np.ndarray,
    canvas: RoadCanvas,
    centre: np.ndarray,
    span: tuple[float, float],
    width: int,
    height: int,
) -> np.ndarray:
    """(height, width, 3) uint8 RGB, north up, of a ``span`` (w, h) metres view at ``centre``.

    ranges (A,): each agent's communication range in metres.
    """
    scale = min(width / span[0], height / span[1])  # px per metre
    cx, cy = float(centre[0]), float(centre[1])

    def to_px(pts: np.ndarray) -> np.ndarray:  # world (..., 2) -> continuous pixels
        return np.stack(
            [width / 2 + (pts[..., 0] - cx) * scale, height / 2 - (pts[..., 1] - cy) * scale],
            axis=-1,
        )

    # road: the canvas resampled into this view (index -> canvas index)
    k = canvas.ppm / scale
    origin = canvas.world_to_canvas(np.array([cx, cy])) - 0.5
    mat = np.array(
        [[k, 0, origin[0] - k * (width / 2 - 0.5)], [0, k, origin[1] - k * (height / 2 - 0.5)]]
    )
    flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
    img = np.empty((height, width, 3), np.uint8)
    img[...] = PALETTE["background"]
    for layer, name in ((canvas.drivable, "drivable"), (canvas.markings, "markings")):
        img[cv2.warpAffine(layer, mat, (width, height), flags=flags) >= 128] = PALETTE[name]

    colour = np.full(state.n, "unobserved", dtype=object)
    colour[batch.shared.any(axis=0)] = "shared"
    colour[batch.seen.any(axis=0)] = "seen"
    colour[batch.rows] = "ego"
    boxes = to_fixed(to_px(box_corners(state.pos, state.yaw, state.size)))  # (N, 4, 2)
    for j in range(state.n):
        cv2.fillConvexPoly(img, boxes[j], PALETTE[colour[j]], cv2.LINE_AA, SHIFT)
    centres = to_px(state.pos[batch.rows])  # (A, 2)
    for vid, centre, r in zip(state.ids[batch.rows], centres, ranges, strict=True):
        c = tuple(int(v) for v in np.round(centre))
        cv2.circle(img, c, max(1, round(r * scale)), PALETTE["ego"], 1, cv2.LINE_AA)
        cv2.putText(
            img,
            str(vid),
            (c[0] + 4, c[1] - 4),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.4,
            (255, 255, 255),
            1,
            cv2.LINE_AA,
        )
    return img
