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
from callwm.bev.road import DRIVABLE_BIT, MARKING_BIT, SHIFT, RoadCanvas, line_px, to_fixed
from callwm.sim.world_state import WorldState

PATH_WIDTH = 0.5  # m: stroke of a waypoint polyline


@dataclass(frozen=True)
class Projection:
    """The vehicles near each agent in that agent's pixel frame, one row per (agent, vehicle)."""

    agent: np.ndarray  # (Q,) index of the agent, 0..A-1
    vehicle: np.ndarray  # (Q,) row of the vehicle in the state
    boxes: np.ndarray  # (Q, 4, 2) int32 fixed-point corners
    boxes_in: np.ndarray  # (Q,) bool: the box overlaps the window
    paths: np.ndarray  # (Q, W+1, 2) int32 fixed-point centre + waypoints
    paths_valid: np.ndarray  # (Q, W+1) bool
    paths_in: np.ndarray  # (Q,) bool: the path has a waypoint (it is near the window)

    def select(self, mask: np.ndarray, inside: np.ndarray) -> np.ndarray:
        """Pair indices whose (agent, vehicle) is set in mask (A, N) and inside the window."""
        return np.flatnonzero(mask[self.agent, self.vehicle] & inside)


def _overlaps_window(uv: np.ndarray, size: int) -> np.ndarray:
    """uv (Q, P, 2): whether each point set's bounding box meets the window."""
    return ((uv.min(axis=1) < size) & (uv.max(axis=1) > 0)).all(axis=-1)


class Rasteriser:
    def __init__(self, frame: BevFrame, canvas: RoadCanvas):
        self.frame = frame
        self.canvas = canvas
        self.path_px = line_px(frame.ppm, PATH_WIDTH)
        # distance from the ego to the window's farthest corner
        m, off = frame.meters, frame.ego_offset
        self.window_radius = float(np.hypot(max(off, m - off), m / 2))

    @staticmethod
    def _paths(state: WorldState) -> tuple[np.ndarray, np.ndarray]:
        """(N, W+1, 2) each vehicle's centre then its waypoints, and (N, W+1) validity."""
        path = np.concatenate([state.pos[:, None, :], state.waypoints], axis=1)
        valid = np.concatenate([np.ones((state.n, 1), bool), state.waypoints_valid], axis=1)
        return path, valid

    def near(self, state: WorldState, rows: np.ndarray) -> np.ndarray:
        """(A, N) bool: vehicles whose box or path may reach each agent's window."""
        path, valid = self._paths(state)
        spread = np.where(valid, np.linalg.norm(path - state.pos[:, None, :], axis=-1), 0.0)
        reach = np.maximum(0.5 * np.hypot(state.size[:, 0], state.size[:, 1]), spread.max(axis=1))
        dist = np.linalg.norm(state.pos[None, :, :] - state.pos[rows][:, None, :], axis=-1)
        return dist <= self.window_radius + reach[None, :]

    def project(self, state: WorldState, rows: np.ndarray) -> Projection:
        f = self.frame
        path, valid = self._paths(state)
        agent, vehicle = np.nonzero(self.near(state, rows))  # (Q,) each
        ego_pos, ego_yaw = state.pos[rows][agent], state.yaw[rows][agent]  # (Q, 2), (Q,)
        # cv2 fills every pixel whose centre touches the outline; half a pixel less on
        # each side makes a box cover exactly the pixels whose centres lie inside it
        drawn = np.maximum(state.size[vehicle] - 1.0 / f.ppm, 0.0)
        corners = box_corners(state.pos[vehicle], state.yaw[vehicle], drawn)  # (Q, 4, 2)
        box_uv = f.world_to_pixel(corners, ego_pos, ego_yaw)
        path_uv = f.world_to_pixel(path[vehicle], ego_pos, ego_yaw)  # (Q, W+1, 2)
        path_valid = valid[vehicle]
        return Projection(
            agent=agent,
            vehicle=vehicle,
            boxes=to_fixed(box_uv),
            boxes_in=_overlaps_window(box_uv, f.size),
            paths=to_fixed(path_uv),
            paths_valid=path_valid,
            paths_in=path_valid[:, 1:].any(axis=1),
        )

    @staticmethod
    def draw_boxes(proj: Projection, mask: np.ndarray, out: np.ndarray) -> None:
        """Fill the boxes of vehicles in mask (A, N) into out (A, S, S)."""
        for q in proj.select(mask, proj.boxes_in):
            # one call per box: fillPoly with a list fills overlaps even-odd
            cv2.fillConvexPoly(out[proj.agent[q]], proj.boxes[q], 255, cv2.LINE_8, SHIFT)

    def draw_paths(self, proj: Projection, mask: np.ndarray, out: np.ndarray) -> None:
        """Draw the waypoint paths of vehicles in mask (A, N) into out (A, S, S)."""
        for q in proj.select(mask, proj.paths_in):
            line = proj.paths[q][proj.paths_valid[q]]
            cv2.polylines(out[proj.agent[q]], [line], False, 255, self.path_px, cv2.LINE_8, SHIFT)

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
        road = self.canvas.crop(self.frame, state.pos[rows], state.yaw[rows])  # (A, S, S)
        for name, bit in (("drivable", DRIVABLE_BIT), ("markings", MARKING_BIT)):
            layer = out[:, CHANNEL_INDEX[name]]
            np.bitwise_and(road, bit, out=layer)
            np.not_equal(layer, 0, out=layer.view(bool))
            layer *= 255
        proj = self.project(state, rows)
        ego = np.zeros((a, state.n), bool)
        ego[np.arange(a), rows] = True
        self.draw_boxes(proj, ego, out[:, CHANNEL_INDEX["ego"]])
        self.draw_paths(proj, ego, out[:, CHANNEL_INDEX["ego_route"]])
        self.draw_boxes(proj, seen & ~ego, out[:, CHANNEL_INDEX["seen"]])
        self.draw_boxes(proj, shared & ~ego, out[:, CHANNEL_INDEX["shared"]])
        self.draw_paths(proj, intentions & ~ego, out[:, CHANNEL_INDEX["intentions"]])
        return out
