"""Top-down pictures of a road network (lanes, junction lanes, markings, driving direction),
with the vehicles of a ``WorldState`` on it for ``TrafficEnv.render``."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from callwm.errors import UserError
from callwm.io import atomic_write_bytes
from callwm.sim.collision import box_corners
from callwm.sim.world_state import RoadGeometry, WorldState

ROAD, MARKING, CENTRE, BACKGROUND = (90, 90, 90), (255, 255, 255), (60, 160, 230), (30, 30, 30)
AGENT, VEHICLE = (40, 40, 230), (200, 200, 200)  # BGR


class MapView:
    """World metres to pixels for a picture of the whole of ``road`` at ``ppm`` pixels per
    metre, north up: ``shape`` (H, W) and ``px`` for points."""

    MARGIN = 5.0  # m around the road

    def __init__(self, road: RoadGeometry, ppm: float):
        xmin, ymin, xmax, ymax = road.bounds
        self.xmin, self.ymax, self.ppm, m = xmin, ymax, ppm, self.MARGIN
        self.shape = (
            int(np.ceil((ymax - ymin + 2 * m) * ppm)),
            int(np.ceil((xmax - xmin + 2 * m) * ppm)),
        )

    @classmethod
    def fit(cls, road: RoadGeometry, max_pixels: int) -> MapView:
        """The view with at most ``max_pixels`` on its longer side."""
        xmin, ymin, xmax, ymax = road.bounds
        longer = max(xmax - xmin, ymax - ymin) + 2 * cls.MARGIN
        return cls(road, max_pixels / longer)

    def px(self, pts: np.ndarray) -> np.ndarray:
        """(..., 2) world -> (..., 2) int32 pixels with 2 fractional bits (OpenCV ``shift=2``)."""
        u = (pts[..., 0] - self.xmin + self.MARGIN) * self.ppm
        v = (self.ymax + self.MARGIN - pts[..., 1]) * self.ppm
        return np.round(np.stack([u, v], axis=-1) * 4).astype(np.int32)


def draw_road(road: RoadGeometry, view: MapView | None = None) -> np.ndarray:
    """(H, W, 3) uint8 BGR image of ``road`` in ``view`` (default: the whole road, north
    up, 1600 pixels on the longer side)."""
    view = view or MapView.fit(road, 1600)
    px = view.px
    img = np.full((*view.shape, 3), BACKGROUND, np.uint8)
    for p in road.lane_polygons:  # one by one: overlapping lanes would cancel out (even-odd)
        cv2.fillPoly(img, [px(p)], ROAD, lineType=cv2.LINE_AA, shift=2)
    cv2.polylines(img, [px(m) for m in road.markings], False, MARKING, 1, cv2.LINE_AA, shift=2)
    for c in road.lane_centerlines:
        cv2.polylines(img, [px(c)], False, CENTRE, 1, cv2.LINE_AA, shift=2)
        end = px(c[-1:])[0]
        cv2.circle(img, tuple(int(v) for v in end), 8, CENTRE, -1, cv2.LINE_AA, shift=2)
    return img


def draw_window(
    road_img: np.ndarray,
    view: MapView,
    state: WorldState,
    centre: np.ndarray,
    size: tuple[int, int],
) -> np.ndarray:
    """(h, w, 3) uint8 BGR: the ``size`` (h, w) window of ``road_img`` (drawn by
    ``draw_road`` for ``view``) centred on world point ``centre``, with every vehicle of
    ``state`` as its box: agents red, background traffic light gray."""
    h, w = size
    cu, cv = view.px(np.asarray(centre, float)) / 4
    u0, v0 = int(round(cu - w / 2)), int(round(cv - h / 2))
    out = np.full((h, w, 3), BACKGROUND, np.uint8)
    su, sv = max(u0, 0), max(v0, 0)
    eu, ev = min(u0 + w, road_img.shape[1]), min(v0 + h, road_img.shape[0])
    if su < eu and sv < ev:
        out[sv - v0 : ev - v0, su - u0 : eu - u0] = road_img[sv:ev, su:eu]
    boxes = view.px(box_corners(state.pos, state.yaw, state.size)) - 4 * np.array([u0, v0])
    for box, agent in zip(boxes.astype(np.int32), state.is_agent.tolist(), strict=True):
        cv2.fillConvexPoly(out, box, AGENT if agent else VEHICLE, cv2.LINE_AA, 2)
    return out


def save_png(img: np.ndarray, out: str | Path) -> Path:
    ok, buf = cv2.imencode(".png", img)
    if not ok:  # pragma: no cover - OpenCV fails only on empty images
        raise UserError(f"could not encode the PNG for '{out}'")
    return atomic_write_bytes(out, buf.tobytes())
