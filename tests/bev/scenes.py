"""Small constructed worlds for the BEV tests: a straight road and hand-placed vehicles."""

from __future__ import annotations

import numpy as np

from callwm.sim.world_state import RoadGeometry, WorldState

CAR = (4.0, 2.0)  # length, width
TRUCK = (10.0, 3.0)


def straight_road(length: float = 200.0, lanes: int = 4, width: float = 3.5) -> RoadGeometry:
    """Lanes along +x from 0 to ``length``, the first centred on y = 0, stacked to the left."""
    x0, x1 = 0.0, length
    polygons, centres, markings = [], [], []
    for i in range(lanes):
        lo, hi = (i - 0.5) * width, (i + 0.5) * width
        polygons.append(np.array([[x0, lo], [x1, lo], [x1, hi], [x0, hi]]))
        centres.append(np.array([[x0, i * width], [x1, i * width]]))
    for i in range(lanes + 1):
        y = (i - 0.5) * width
        markings.append(np.array([[x0, y], [x1, y]]))
    top = (lanes - 0.5) * width
    return RoadGeometry(
        name="straight",
        lane_polygons=tuple(polygons),
        lane_centerlines=tuple(centres),
        lane_widths=np.full(lanes, width),
        markings=tuple(markings),
        bounds=(x0, -0.5 * width, x1, top),
    )


def world(
    pos,
    yaw=None,
    size=None,
    agents=(0,),
    connected=None,
    waypoints=None,
    road: RoadGeometry | None = None,
) -> WorldState:
    """A WorldState of vehicles at ``pos`` (N, 2); cars facing +x unless told otherwise."""
    pos = np.asarray(pos, float).reshape(-1, 2)
    n = pos.shape[0]
    yaw = np.zeros(n) if yaw is None else np.asarray(yaw, float)
    size = np.tile(CAR, (n, 1)) if size is None else np.asarray(size, float).reshape(n, 2)
    is_agent = np.zeros(n, bool)
    is_agent[list(agents)] = True
    connected = np.ones(n, bool) if connected is None else np.asarray(connected, bool)
    if waypoints is None:  # 5 waypoints, 3 m apart, straight ahead
        ahead = np.arange(1, 6)[:, None] * 3.0 * np.stack([np.cos(yaw), np.sin(yaw)], 1)[:, None]
        waypoints = pos[:, None, :] + ahead  # (N, 5, 2)
    waypoints = np.asarray(waypoints, float)
    return WorldState(
        step=0,
        time=0.0,
        ids=np.arange(100, 100 + n, dtype=np.int64),
        pos=pos,
        yaw=yaw,
        speed=np.zeros(n),
        size=size,
        is_agent=is_agent,
        is_connected=connected,
        waypoints=waypoints,
        waypoints_valid=np.ones(waypoints.shape[:2], bool),
        road=road if road is not None else straight_road(),
    )


def moved(state: WorldState, row: int, pos) -> WorldState:
    """The same world with vehicle ``row`` moved to ``pos``."""
    p = state.pos.copy()
    p[row] = pos
    wp = state.waypoints + (p - state.pos)[:, None, :]
    return WorldState(**{**state.__dict__, "pos": p, "waypoints": wp})
