"""Plain-numpy snapshots of the world: what ``bev``, ``comm`` and ``marl`` see of ``sim``.

Nothing here is a SUMO type or id. Units are metres, seconds and radians; the world frame
has x east, y north and yaw counter-clockwise from +x. Positions are box centres (SUMO's
front-bumper convention is converted inside ``sim``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RoadGeometry:
    """Geometry of one road network, fixed for a whole run.

    Lanes include junction-internal lanes, so the drivable area is the union of
    ``lane_polygons``.
    """

    name: str
    lane_polygons: tuple[np.ndarray, ...]  # each (P, 2): a closed outline of one lane
    lane_centerlines: tuple[np.ndarray, ...]  # each (P, 2): centre line, driving direction
    lane_widths: np.ndarray  # (L,) metres
    markings: tuple[np.ndarray, ...]  # each (P, 2): a lane-boundary polyline to paint
    bounds: tuple[float, float, float, float]  # xmin, ymin, xmax, ymax of all lanes
    # per marking: painted broken (between lanes of one direction) or solid (road edges);
    # empty: all solid. Broken lines let a BEV show the ego's own speed on a bare road.
    dashed: tuple[bool, ...] = ()


@dataclass(frozen=True)
class WorldState:
    """One 0.1 s snapshot, one row per vehicle present (agents and background)."""

    step: int
    time: float  # s since the episode started
    ids: np.ndarray  # (N,) int64, stable for a vehicle's lifetime, never reused in a run
    pos: np.ndarray  # (N, 2) float64 box centre
    yaw: np.ndarray  # (N,) float64
    speed: np.ndarray  # (N,) float64 m/s
    size: np.ndarray  # (N, 2) float64 length, width
    is_agent: np.ndarray  # (N,) bool
    is_connected: np.ndarray  # (N,) bool: can send and receive messages
    waypoints: np.ndarray  # (N, W, 2) float64 planned waypoints (the intention)
    waypoints_valid: np.ndarray  # (N, W) bool
    road: RoadGeometry

    @property
    def n(self) -> int:
        return int(self.ids.shape[0])

    @property
    def agent_rows(self) -> np.ndarray:
        """Row indices of the agents, in ``ids`` order."""
        return np.flatnonzero(self.is_agent)
