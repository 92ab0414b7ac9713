"""Semantic BEV rasters of many agents at once: road crops, vehicle boxes, waypoint paths.

Which vehicles go into which channel is decided by the caller (the observers) as
(A, N) masks; this module only draws. Vehicles are filled rotated boxes, waypoints are
polylines from the vehicle's centre through its valid planned waypoints.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from callwm.bev.boxes import box_corners
from callwm.bev.frame import CHANNEL_INDEX, CHANNELS, BevFrame
from callwm.bev.road import SHIFT, RoadCanvas, line_px, to_fixed
from callwm.sim.world_state import WorldState

PATH_WIDTH = 0.5  # m: stroke of a waypoint polyline


@dataclass(frozen=True)
class Projection:
    """Every vehicle of one step in every agent's pixel frame."""

    rows: np.ndarray  # (A,) vehicle rows of the agents
    boxes: np.ndarray  # (A, N, 4, 2) int32 fixed-point corners
    boxes_in: np.ndarray  # (A, N) bool: the box overlaps the window
    paths: np.ndarray  # (A, N, W+1, 2) int32 fixed-point centre + waypoints
    paths_valid: np.ndarray  # (N, W+1) bool
    paths_in: np.ndarray  # (A, N) bool: the path has a waypoint and overlaps the window


def _overlaps_window(uv: np.ndarray, valid: np.ndarray, size: int) -> np.ndarray:
    """uv (A, N, P, 2) with valid (N, P): whether each point set's bounding box meets the window."""
    lo = np.where(valid[None, :, :, None], uv, np.inf).min(axis=2)  # (A, N, 2)
    hi = np.where(valid[None, :, :, None], uv, -np.inf).max(axis=2)
    return ((lo < size) & (hi > 0)).all(axis=-1)


class Rasteriser:
    def __init__(self, frame: BevFrame, canvas: RoadCanvas):
        self.frame = frame
        self.canvas = canvas
        self.path_px = line_px(frame.ppm, PATH_WIDTH)

    def project(self, state: WorldState, rows: np.ndarray) -> Projection:
        f, n = self.frame, state.n
        pos, yaw = state.pos[rows], state.yaw[rows]  # (A, 2), (A,)
        # cv2 fills every pixel whose centre touches the outline; half a pixel less on
        # each side makes a box cover exactly the pixels whose centres lie inside it
        drawn = np.maximum(state.size - 1.0 / f.ppm, 0.0)
        corners = box_corners(state.pos, state.yaw, drawn).reshape(1, n * 4, 2)
        box_uv = f.world_to_pixel(corners, pos, yaw).reshape(-1, n, 4, 2)  # (A, N, 4, 2)
        w = state.waypoints.shape[1]
        path = np.concatenate([state.pos[:, None, :], state.waypoints], axis=1)  # (N, W+1, 2)
        valid = np.concatenate([np.ones((n, 1), bool), state.waypoints_valid], axis=1)
        path_uv = f.world_to_pixel(path.reshape(1, -1, 2), pos, yaw).reshape(-1, n, w + 1, 2)
        all_valid = np.ones((n, 4), bool)
        return Projection(
            rows=rows,
            boxes=to_fixed(box_uv),
            boxes_in=_overlaps_window(box_uv, all_valid, f.size),
            paths=to_fixed(path_uv),
            paths_valid=valid,
            paths_in=_overlaps_window(path_uv, valid, f.size) & valid[:, 1:].any(axis=1),
        )

    @staticmethod
    def draw_boxes(proj: Projection, mask: np.ndarray, out: np.ndarray) -> None:
        """Fill the boxes of vehicles in mask (A, N) into out (A, S, S)."""
        for a in range(out.shape[0]):
            for j in np.flatnonzero(mask[a] & proj.boxes_in[a]):
                # one call per box: fillPoly with a list fills overlaps even-odd
                cv2.fillConvexPoly(out[a], proj.boxes[a, j], 255, cv2.LINE_8, SHIFT)

    def draw_paths(self, proj: Projection, mask: np.ndarray, out: np.ndarray) -> None:
        """Draw the waypoint paths of vehicles in mask (A, N) into out (A, S, S)."""
        for a in range(out.shape[0]):
            lines = [
                proj.paths[a, j][proj.paths_valid[j]]
                for j in np.flatnonzero(mask[a] & proj.paths_in[a])
            ]
            if lines:
                cv2.polylines(out[a], lines, False, 255, self.path_px, cv2.LINE_8, SHIFT)

    def render(
        self,
        state: WorldState,
        rows: np.ndarray,
        seen: np.ndarray,
        shared: np.ndarray,
        intentions: np.ndarray,
    ) -> np.ndarray:
        """(A, C, S, S) uint8 rasters of the agents at ``rows`` (A,).

        seen, shared, intentions: (A, N) bool masks of the vehicles to draw in those
        channels. The ego's own box and route fill the ``ego`` and ``ego_route`` channels.
        """
        a, s = rows.shape[0], self.frame.size
        out = np.zeros((a, len(CHANNELS), s, s), np.uint8)
        road = self.canvas.crop(self.frame, state.pos[rows], state.yaw[rows])  # (A, 2, S, S)
        out[:, CHANNEL_INDEX["drivable"]] = road[:, 0]
        out[:, CHANNEL_INDEX["markings"]] = road[:, 1]
        proj = self.project(state, rows)
        ego = np.zeros((a, state.n), bool)
        ego[np.arange(a), rows] = True
        self.draw_boxes(proj, ego, out[:, CHANNEL_INDEX["ego"]])
        self.draw_paths(proj, ego, out[:, CHANNEL_INDEX["ego_route"]])
        self.draw_boxes(proj, seen & ~ego, out[:, CHANNEL_INDEX["seen"]])
        self.draw_boxes(proj, shared & ~ego, out[:, CHANNEL_INDEX["shared"]])
        self.draw_paths(proj, intentions & ~ego, out[:, CHANNEL_INDEX["intentions"]])
        return out
