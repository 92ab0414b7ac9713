"""Semantic BEV rasters of many agents at once: road crops, vehicle boxes, waypoint paths.

Which vehicles go into which channel is decided by the caller (the observers) as
(A, N) masks; this module only draws. Vehicles are filled rotated boxes, waypoints are
polylines from the vehicle's centre through its valid planned waypoints. The
``ego_speed`` channel is a gauge, not a place: the share of its pixels that is filled
(row by row from the bottom) is the ego's speed over the car's top speed, so one frame
shows how fast the ego goes - which the reward's progress term depends on and a bare road
does not show - finely enough that one step of acceleration changes many pixels.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from callwm.bev.boxes import box_corners
from callwm.bev.frame import CHANNEL_INDEX, CHANNELS, BevFrame
from callwm.bev.road import DRIVABLE_BIT, MARKING_BIT, SHIFT, RoadCanvas, line_px, to_fixed
from callwm.sim.dynamics import Bicycle
from callwm.sim.world_state import WorldState

PATH_WIDTH = 0.5  # m: stroke of a waypoint polyline
SPEED_GAUGE_FULL = Bicycle.max_speed  # m/s at which the ego_speed gauge is full


@dataclass(frozen=True)
class Projection:
    """The vehicles near each agent, one row per (agent, vehicle) pair."""

    agent: np.ndarray  # (Q,) index of the agent, 0..A-1
    vehicle: np.ndarray  # (Q,) row of the vehicle in the state
    inside: np.ndarray  # (Q,) bool: the vehicle's box may overlap the agent's window

    def select(self, mask: np.ndarray, inside: bool = True) -> np.ndarray:
        """Pair indices whose (agent, vehicle) is set in mask (A, N) (and inside the window)."""
        hit = mask[self.agent, self.vehicle]
        return np.flatnonzero(hit & self.inside if inside else hit)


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
        agent, vehicle = np.nonzero(self.near(state, rows))  # (Q,) each
        centre = f.world_to_pixel(
            state.pos[vehicle][:, None], state.pos[rows][agent], state.yaw[rows][agent]
        )[:, 0]
        radius = 0.5 * np.hypot(state.size[vehicle, 0], state.size[vehicle, 1]) * f.ppm  # (Q,) px
        inside = (np.abs(centre - f.size / 2) <= f.size / 2 + radius[:, None]).all(axis=1)
        return Projection(agent=agent, vehicle=vehicle, inside=inside)

    def draw_boxes(
        self,
        state: WorldState,
        rows: np.ndarray,
        proj: Projection,
        masks: list[np.ndarray],
        outs: list[np.ndarray],
    ) -> None:
        """Fill the boxes of vehicles in each mask (A, N) into the matching out (A, S, S).

        The masks should not overlap; all boxes are projected in one pass.
        """
        label = np.zeros(masks[0].shape, np.int8)  # (A, N): 1 + index of the layer, 0: none
        for i, mask in enumerate(masks):
            label[mask] = i + 1
        q = proj.select(label > 0)
        a, v = proj.agent[q], proj.vehicle[q]
        # cv2 fills every pixel whose centre touches the outline; half a pixel less on
        # each side makes a box cover exactly the pixels whose centres lie inside it
        drawn = np.maximum(state.size[v] - 1.0 / self.frame.ppm, 0.0)
        corners = box_corners(state.pos[v], state.yaw[v], drawn)  # (q, 4, 2)
        boxes = to_fixed(self.frame.world_to_pixel(corners, state.pos[rows][a], state.yaw[rows][a]))
        for i, layer, box in zip(a.tolist(), (label[a, v] - 1).tolist(), boxes, strict=True):
            # one call per box: fillPoly with a list fills overlaps even-odd
            cv2.fillConvexPoly(outs[layer][i], box, 255, cv2.LINE_8, SHIFT)

    def draw_paths(
        self,
        state: WorldState,
        rows: np.ndarray,
        proj: Projection,
        mask: np.ndarray,
        out: np.ndarray,
    ) -> None:
        """Draw the waypoint paths (centre, then valid waypoints) of vehicles in mask (A, N)."""
        q = proj.select(mask, inside=False)  # a path may enter the window from outside
        path, valid = self._paths(state)
        q = q[valid[proj.vehicle[q], 1:].any(axis=1)]  # vehicles with a waypoint
        a, v = proj.agent[q], proj.vehicle[q]  # pairs come sorted by agent
        if a.size == 0:
            return
        pts = to_fixed(self.frame.world_to_pixel(path[v], state.pos[rows][a], state.yaw[rows][a]))
        lines = [line[ok] for line, ok in zip(pts, valid[v], strict=True)]
        starts = np.flatnonzero(np.diff(a, prepend=-1))  # first pair of each agent
        for start, end in zip(starts, [*starts[1:], a.size], strict=True):
            # one call per agent: polylines draws each line on its own
            cv2.polylines(
                out[a[start]], lines[start:end], False, 255, self.path_px, cv2.LINE_8, SHIFT
            )

    def draw_speed_gauges(self, state: WorldState, rows: np.ndarray, out: np.ndarray) -> None:
        """Fill each agent's speed gauge out (A, S, S): its last round(S * S * v / full)
        pixels in row-major order, i.e. whole rows from the bottom and the rest of the
        next row from its right."""
        a, s = out.shape[0], out.shape[-1]
        share = np.minimum(np.maximum(state.speed[rows] / SPEED_GAUGE_FULL, 0.0), 1.0)
        filled = np.round(share * s * s).astype(np.int64)  # (A,)
        flat = out.reshape(a, s * s)
        flat[np.arange(s * s)[None, :] >= s * s - filled[:, None]] = 255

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
        masks = [ego, seen & ~ego, shared & ~ego & ~seen]
        layers = [out[:, CHANNEL_INDEX[name]] for name in ("ego", "seen", "shared")]
        self.draw_boxes(state, rows, proj, masks, layers)
        self.draw_speed_gauges(state, rows, out[:, CHANNEL_INDEX["ego_speed"]])
        self.draw_paths(state, rows, proj, ego, out[:, CHANNEL_INDEX["ego_route"]])
        self.draw_paths(state, rows, proj, intentions & ~ego, out[:, CHANNEL_INDEX["intentions"]])
        return out
