"""Top-down PNG of a road network: lanes, junction lanes, markings, driving direction."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from callwm.errors import UserError
from callwm.io import atomic_write_bytes
from callwm.sim.world_state import RoadGeometry

ROAD, MARKING, CENTRE, BACKGROUND = (90, 90, 90), (255, 255, 255), (60, 160, 230), (30, 30, 30)


def draw_road(road: RoadGeometry, max_pixels: int = 1600) -> np.ndarray:
    """(H, W, 3) uint8 BGR image of ``road``, north up, at most ``max_pixels`` per side."""
    xmin, ymin, xmax, ymax = road.bounds
    margin = 5.0
    ppm = max_pixels / max(xmax - xmin + 2 * margin, ymax - ymin + 2 * margin)
    w = int(np.ceil((xmax - xmin + 2 * margin) * ppm))
    h = int(np.ceil((ymax - ymin + 2 * margin) * ppm))

    def px(pts: np.ndarray) -> np.ndarray:  # (P, 2) world -> (P, 2) int pixel, y flipped
        u = (pts[:, 0] - xmin + margin) * ppm
        v = (ymax + margin - pts[:, 1]) * ppm
        return np.round(np.stack([u, v], axis=1) * 4).astype(np.int32)  # 2 fractional bits

    img = np.full((h, w, 3), BACKGROUND, np.uint8)
    for p in road.lane_polygons:  # one by one: overlapping lanes would cancel out (even-odd)
        cv2.fillPoly(img, [px(p)], ROAD, lineType=cv2.LINE_AA, shift=2)
    cv2.polylines(img, [px(m) for m in road.markings], False, MARKING, 1, cv2.LINE_AA, shift=2)
    for c in road.lane_centerlines:
        cv2.polylines(img, [px(c)], False, CENTRE, 1, cv2.LINE_AA, shift=2)
        end = px(c[-1:])[0]
        cv2.circle(img, tuple(int(v) for v in end), 8, CENTRE, -1, cv2.LINE_AA, shift=2)
    return img


def save_png(img: np.ndarray, out: str | Path) -> Path:
    ok, buf = cv2.imencode(".png", img)
    if not ok:  # pragma: no cover - OpenCV fails only on empty images
        raise UserError(f"could not encode the PNG for '{out}'")
    return atomic_write_bytes(out, buf.tobytes())
