"""The straight multi-lane highway stretch of a converted network, where a task's agents drive.

A CARLA town marks no task section; it is found in the network itself. Among the normal
edges with exactly ``lanes`` car lanes whose centre lines keep their direction (turning by
at most ``MAX_TURN`` along the edge), the longest one holds the section (ties go to the
smallest edge id, so the choice depends only on the network). The section is centred on
that edge, so traffic from the junction behind it arrives at it and the agents' routes end
before the junction ahead.
"""

from __future__ import annotations

import numpy as np

from callwm.errors import UserError
from callwm.sim import polyline
from callwm.sim.netgen import Section
from callwm.sim.network import Network

MAX_TURN = np.radians(5.0)  # the most an edge's lane may turn and still count as straight


def lane_turn(shape: np.ndarray) -> float:
    """How far a lane's direction ranges along its centre line, radians."""
    h = np.unwrap(polyline.headings(shape))
    return float(h.max() - h.min())


def straight_section(net: Network, lanes: int, length: float) -> Section:
    """A ``length`` m section centred on the longest straight edge with ``lanes`` car lanes."""
    best: tuple[float, str] | None = None
    for edge in sorted(net.edges):
        ids = net.edges[edge]
        if len(ids) != lanes or any(lane_turn(net.lanes[i].shape) > MAX_TURN for i in ids):
            continue
        span = min(net.lanes[i].shape_length for i in ids)
        if best is None or span > best[0]:
            best = (span, edge)
    if best is None:
        raise UserError(f"map '{net.name}' has no straight edge with {lanes} car lanes")
    span, edge = best
    return Section(edge=edge, start=max((span - length) / 2, 0.0))
